# Settings of the bundled model (src/cc_motiongen/assets/model), trained on the built-in corpus
# plus the real music of ../shared/data (two recordings held out) by one command:
#   bash scripts/train_bundled.sh runs/bundled
# Small on purpose: it trains on a 2-core CPU and samples a phrase grid of 128 frames, which the
# sampler resamples to motion.fps (see README, "The bundled model").
diffusion:
  # v prediction (x0 = sqrt(a) x_t - sqrt(1 - a) v): the x0 estimate is anchored to the input.
  # The U-Net ends in a GroupNorm, which cannot pass its input's level on: an x0-predicting model
  # ignored where the dancer stood (its estimate moved 0.014 m per metre the input phrase moved,
  # docs/training.md, "Where the dancer is"); with eps prediction the estimate at near-zero SNR
  # amplifies the eps error ~34x at the first DDIM steps, while a v model's stays bounded.
  prediction: v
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
  ema_decay: 0.99
  seed: 0
  # The structure-aware losses (velocity/acceleration of the x0 estimate) are off: on a v
  # model's estimate, which holds the input's noise at low SNR, their derivative residuals start
  # ~1000x the diffusion loss and drown it (docs/training.md, "Where the dancer is").
run:
  max_steps: 1000
  checkpoint_every: 250
  val_every: 250
  sample_every: 100000
  log_every: 25
data:
  cache: memory
  target_frames: 128
  energy_scale: 0.2
  # each training phrase in the floor frame of its first frame (data/floor_frame.py)
  phrase_frame: floor
