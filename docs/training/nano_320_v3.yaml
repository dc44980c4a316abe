# The 1,000-image CPU budget of docs/training (1,240 steps of batch 16, as the old nano_320.yaml run) with
# the issue-12 trainer and the settings the overfit runs 4-6 found: the centre OKS falloff widened
# (oks_sigma 0.05), the depth term in log depth, a gradient-norm guard that bites only in the first
# warm-up steps, and a learning rate between the old run's (0.01 at batch 16) and the overfit runs' (0.02
# at batch 4). Data: configs/train_320.yaml (scenes 0-39), validation on configs/test_320.yaml (40-43).
model: nano
input_size: [320, 256]
epochs: 20
batch_size: 16
base_lr: 0.16            # per 64 images -> 0.04 at batch 16
warmup_epochs: 1
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 1
val_every: 5
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks_sigma: 0.05, depth_space: log}
