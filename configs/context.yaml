# The bundled model's settings (configs/bundled.yaml) plus the history context (docs/context.md):
# each phrase is conditioned on the summaries of the phrases before it, its position in the
# song, its bar phase and (where the metadata has them) style and section.
#   cc-motiongen synth-data --out corpus --tracks 64 --seed 0
#   cc-motiongen train --data corpus --out runs/context --config configs/context.yaml
# Everything below but the context keys is configs/bundled.yaml:
# Small on purpose: it trains on a 2-core CPU and samples a phrase grid of 128 frames, which the
# sampler resamples to motion.fps (see README, "The bundled model").
diffusion:
  # x0 prediction: with eps prediction the x0 estimate at near-zero SNR amplifies the eps
  # error ~34x at the first DDIM steps; an under-trained eps model then locks the sample at
  # ~3x the data's std (measured), while an x0 model's estimate stays bounded.
  prediction: x0
unet:
  base_channels: 32
  channel_mults: [1, 2, 4]
  attention_levels: [2]
  attention_heads: 4
  context_dim: 64
  history_context: true
  context_history: 8
  context_layers: 2
  context_heads: 4
training:
  batch_size: 32
  lr: 0.0008
  warmup_steps: 100
  cond_dropout: 0.1
  ema_decay: 0.995
  seed: 0
  context_dropout: 0.1
  context_corrupt: 0.5
  context_corrupt_std: 0.3
  context_label_dropout: 0.5
run:
  max_steps: 1200
  checkpoint_every: 250
  val_every: 250
  sample_every: 100000
  log_every: 25
data:
  cache: memory
  target_frames: 128
  energy_scale: 0.2
