# Ablation "no-audio-conditioner": configs/bundled.yaml with one change,
# unet.conditioner: none (default concat): the denoiser has no audio input at all.
# The bundled model has no learned AudioConditioner (unet.conditioner is concat: raw audio
# features are concatenated to the motion at the U-Net input), so removing the audio conditioning
# of the bundled model means removing that input: this model learns the motion prior alone and
# ignores the music it is given (guidance then has no effect). Trained like the bundled model:
#   bash scripts/train_bundled.sh runs/bundled   # writes the corpus runs/bundled/corpus
#   cc-motiongen train --data runs/bundled/corpus --out runs/no-audio-conditioner --config configs/ablation-no-audio-conditioner.yaml
# tests/evaluation/test_ablation_configs.py checks that this file differs from bundled.yaml in that
# key alone.
diffusion:
  # v prediction (Salimans & Ho 2022): x0 = sqrt(a) x_t - sqrt(1 - a) v follows its input at low
  # noise, where an x0 head behind the U-Net's last GroupNorm regressed to the corpus mean (a
  # dancer who barely left the spot: root speed 0.22x the data's).
  prediction: v
unet:
  base_channels: 32
  conditioner: none  # ablated: bundled.yaml leaves the default, concat
  channel_mults: [1, 2, 4]
  attention_levels: [2]
  attention_heads: 4
  kernel_size: 3
training:
  batch_size: 32
  lr: 0.0008
  warmup_steps: 200
  cond_dropout: 0.1
  ema_decay: 0.999
  seed: 0
  # No structure losses: on a v model's x0 estimate they are derivatives of the input's noise
  # at low noise levels (train/loss_velocity 1317 at step 25 against a diffusion loss near 1).
  loss_velocity: 0.0
  loss_acceleration: 0.0
run:
  max_steps: 10000
  checkpoint_every: 2000
  val_every: 2000
  sample_every: 100000
  log_every: 50
data:
  cache: memory
  target_frames: 128
  energy_scale: 0.2
  # each phrase in the floor frame of its first frame: where a phrase starts and which way the
  # dancer faces are not in the music (data/floor_frame.py)
  phrase_frame: floor
