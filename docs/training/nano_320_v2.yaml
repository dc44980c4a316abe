# The 1,000-image CPU budget of docs/training with the issue-12 trainer (prepared, not yet run): the data
# recipe of nano_320.yaml (configs/train_320.yaml, held-out scenes of configs/test_320.yaml), the
# reference loss scales (trainer defaults), no gradient clipping, validation on the held-out scenes.
model: nano
input_size: [320, 256]
epochs: 20
batch_size: 16
base_lr: 0.04
warmup_epochs: 1
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 1
val_every: 5
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
