# The bundled model's settings (configs/bundled.yaml) plus the history context (docs/context.md):
# each phrase is conditioned on the summaries of the phrases before it, its position in the
# song, its bar phase and (where the metadata has them) style and section.
#   cc-motiongen synth-data --out corpus --tracks 64 --seed 0
#   cc-motiongen train --data corpus --out runs/context --config configs/context.yaml
# Everything below but the context keys is configs/bundled.yaml:
diffusion:
  # v prediction (Salimans & Ho 2022): x0 = sqrt(a) x_t - sqrt(1 - a) v follows its input at low
  # noise, where an x0 head behind the U-Net's last GroupNorm regressed to the corpus mean (a
  # dancer who barely left the spot: root speed 0.22x the data's).
  prediction: v
unet:
  base_channels: 32
  channel_mults: [1, 2, 4]
  attention_levels: [2]
  attention_heads: 4
  kernel_size: 3
  context_dim: 64
  history_context: true
  context_history: 8
  context_layers: 2
  context_heads: 4
training:
  batch_size: 32
  lr: 0.0008
  warmup_steps: 200
  cond_dropout: 0.1
  ema_decay: 0.999
  seed: 0
  context_dropout: 0.1
  context_corrupt: 0.5
  context_corrupt_std: 0.3
  context_label_dropout: 0.5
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
