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
  # v prediction: the x0 estimate is anchored to the input (configs/bundled.yaml says why).
  prediction: v
unet:
  base_channels: 32
  channel_mults: [1, 2, 4]
  attention_levels: [2]
  attention_heads: 4
  kernel_size: 3
  conditioner: none  # ablated: bundled.yaml leaves the default, concat
training:
  batch_size: 32
  lr: 0.0008
  warmup_steps: 100
  cond_dropout: 0.1
  ema_decay: 0.99
  seed: 0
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
  phrase_frame: floor
