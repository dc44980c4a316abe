# Run 9: run 8 (overfit_nano256_r8.yaml) at the data's own resolution, 320x256 (the images are 320x240,
# run 8 shrank them to 256x192), 6,000 steps, and the ADD and depth terms weighted 2: at the end of run 8
# the remaining error was depth and centre (translation 5.15 mm mean, 11 of 110 targets beyond 0.1 d),
# with the ADD term's share of the loss at 0.09 of 1.5. Everything else as run 8: scene 40 of the held-out
# data (25 images), nano, no augmentation, batch 4, no EMA, lr 0.02, grad_clip 150, oks_sigma 0.05,
# log-depth term.
model: nano
input_size: [320, 256]
epochs: 1000
max_steps: 6000
batch_size: 4
base_lr: 0.32            # per 64 images -> 0.02 at batch 4
warmup_epochs: 20
ema: false
num_workers: 0
threads: 1
grad_clip: 150
augment: {enabled: false}
loss: {oks_sigma: 0.05, depth_space: log, add: 2.0, ard: 2.0}
