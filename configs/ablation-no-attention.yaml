# Ablation "no-attention": configs/bundled.yaml with one change, unet.attention_levels
# [2] -> [] (the U-Net has no self-attention at any level). Trained like the bundled model:
#   bash scripts/train_bundled.sh runs/bundled   # writes the corpus runs/bundled/corpus
#   cc-motiongen train --data runs/bundled/corpus --out runs/no-attention --config configs/ablation-no-attention.yaml
# then evaluated with cc-motiongen evaluate --model runs/no-attention/model (docs/evaluation.md).
# tests/evaluation/test_ablation_configs.py checks that this file differs from bundled.yaml in that
# key alone.
diffusion:
  # v prediction (Salimans & Ho 2022): x0 = sqrt(a) x_t - sqrt(1 - a) v follows its input at low
  # noise, where an x0 head behind the U-Net's last GroupNorm regressed to the corpus mean (a
  # dancer who barely left the spot: root speed 0.22x the data's).
  prediction: v
unet:
  base_channels: 32
  channel_mults: [1, 2, 4]
  attention_levels: []  # ablated: bundled.yaml has [2]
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
