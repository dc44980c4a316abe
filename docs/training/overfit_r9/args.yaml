dataset: test320
split: test
scenes:
- 40
device: cpu
val_dataset: null
val_split: test
cmd: train
out: runs/overfit_r9
config:
  model: nano
  input_size:
  - 320
  - 256
  epochs: 1000
  batch_size: 4
  base_lr: 0.32
  momentum: 0.9
  weight_decay: 0.0005
  warmup_epochs: 20.0
  min_lr_ratio: 0.05
  ema: false
  ema_decay: 0.9998
  min_visib: 0.1
  num_workers: 0
  threads: 1
  seed: 0
  max_steps: 6000
  augment:
    enabled: false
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
    oks_sigma: 0.05
    depth_space: log
    add: 2.0
    ard: 2.0
  points: 256
  grad_clip: 150.0
  bn_eps: 0.001
  bn_momentum: 0.03
  allocentric: false
  classes: per_object
  amp: true
  val_every: 0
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
