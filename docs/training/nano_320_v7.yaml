# The 1,000-image CPU budget run, fifth try: v5 without the axis term (loss.axis 0). The old trainer
# (no axis term, rotation target turned about the axis for every berry) run on this session's data fits
# translation better in training (ADD 0.76 against v5's 0.87 over the last 100 steps, depth 0.105 against
# 0.124) and scores higher ADD-S held out; the axis L1 (about 1.7, the largest pose term, near a random
# direction's 2.0 for all 1,240 steps) is the one term v5 adds to the shared pose branch.
model: nano
input_size: [320, 256]
epochs: 20
batch_size: 16
base_lr: 0.04            # per 64 images -> 0.01 at batch 16, as the old run
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 1
val_every: 5
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {axis: 0.0, oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: z, depth_space: log}
classes: single
