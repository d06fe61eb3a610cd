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
  conditioner: none  # ablated: bundled.yaml leaves the default, concat
training:
  batch_size: 32
  lr: 0.0008
  warmup_steps: 100
  cond_dropout: 0.1
  ema_decay: 0.995
  seed: 0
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
