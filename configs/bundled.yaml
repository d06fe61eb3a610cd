# Settings of the bundled model (src/cc_motiongen/assets/model), trained on the built-in corpus
# plus the real music of ../shared/data (two recordings held out) by one command:
#   bash scripts/train_bundled.sh runs/bundled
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
  kernel_size: 3
training:
  batch_size: 32
  lr: 0.0008
  warmup_steps: 100
  cond_dropout: 0.1
  ema_decay: 0.995
  seed: 0
  # Structure-aware losses on the predicted clean motion (velocity and acceleration of the
  # predicted x0 against the data's): chosen by `cc-motiongen evaluate` over 0 vs 0.2, kernel 3
  # vs 5 and 1200 vs 2400 steps (README, "The bundled model").
  loss_velocity: 0.2
  loss_acceleration: 0.2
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
