# The overfit experiment of issue 12: one scene (25 images) of data/test320, nano at 160x128, no
# augmentation, 2,500 steps, the reference's loss scales (trainer defaults), no gradient clipping.
model: nano
input_size: [160, 128]
epochs: 417              # 25 images / batch 4 = 6 steps per epoch -> 2,502 steps, capped at 2,500
max_steps: 2500
batch_size: 4
base_lr: 0.04            # per 64 images -> 0.0025 at batch 4
warmup_epochs: 10
ema: false               # evaluate the trained weights themselves
num_workers: 0
threads: 1
augment: {enabled: false}
