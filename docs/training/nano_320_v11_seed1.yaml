# Budget run v11, seed 1: v11 unchanged but for the seed.
# Budget run v11: v10 with the BatchNorm of the old trainer (PyTorch defaults: eps 1e-5, momentum 0.1) in place
# of YOLOX's (1e-3, 0.03): in training v10 fits as well as the old trainer, on held-out scenes it detects less.
# Budget run v10: v9 (AdamW) with the learning rate doubled: 0.004 at batch 16 (base_lr 0.016 per 64).
# Budget run v9: v5 (below) with AdamW (optimizer: adamw) at 0.002 for batch 16 (base_lr 0.008 per 64), beta1
# 0.9: the optimizer ultralytics picks for schedules under 10,000 steps, at its lr for one class.
# v5: v4 (one class) with the old run's loss weights and learning
# rate (nano_320.yaml: centre OKS weight 1 with its falloff 2 * 0.1^2 * area, i.e. oks_sigma 0.0707 in
# today's 4 sigma^2 area form; rot6d L1 as a mean over the 6 components; depth error relative to z; lr 0.01
# at batch 16, warm-up 0.5 epoch). Kept from issue 12: the per-object rotation target, the axis term, the
# log-depth term, a gradient-norm guard that rarely bites (the old run clipped at 10, nearly every step).
# v3/v4 (the reference's scales, lr 0.04) had rotation unlearned (axis error ~85 deg) at epoch 9.
model: nano
input_size: [320, 256]
epochs: 20
batch_size: 16
base_lr: 0.016           # per 64 images -> 0.004 at batch 16
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 1
val_every: 5
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: z, depth_space: log}
classes: single
optimizer: adamw
bn_eps: 1.0e-5
bn_momentum: 0.1
seed: 1
