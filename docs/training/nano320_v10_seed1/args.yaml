dataset: train320
split: train_pbr
scenes: null
device: cpu
val_dataset: test320
val_split: test
cmd: train
out: runs/nano320_v10_seed1
config:
  model: nano
  input_size:
  - 320
  - 256
  epochs: 20
  batch_size: 16
  base_lr: 0.016
  optimizer: adamw
  momentum: 0.9
  weight_decay: 0.0005
  warmup_epochs: 0.5
  min_lr_ratio: 0.05
  ema: true
  ema_decay: 0.9998
  min_visib: 0.1
  num_workers: 1
  threads: 1
  seed: 1
  max_steps: 0
  augment:
    enabled: true
    rotation_deg: 10.0
    translation: 0.1
    scale:
    - 0.9
    - 1.1
    hsv:
    - 0.015
    - 0.5
    - 0.35
  loss:
    oks: 1.0
    oks_sigma: 0.0707
    rot_reduction: mean
    depth_norm: z
    depth_space: log
  points: 256
  grad_clip: 150.0
  bn_eps: 0.001
  bn_momentum: 0.03
  allocentric: false
  rot_tower: false
  axis_only_epochs: 0.0
  classes: single
  amp: true
  val_every: 5
  tensorboard: false
model: null
input_size: null
epochs: null
batch_size: null
max_steps: null
workers: null
no_amp: false
resume: false
overwrite: false
val_scenes: null
val_every: null
tensorboard: false
