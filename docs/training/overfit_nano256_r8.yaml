# Run 8: run 6 (overfit_nano256_r6.yaml) trained twice as long, 5,000 steps instead of 2,500 (the cosine
# schedule stretched to match): in runs 5-7 the loss was still falling at step 2,500 and the remaining
# error was depth (about 3 % on a few berries). Everything else as run 6: one scene of the held-out data
# (25 images), nano at 256x192, no augmentation, batch 4, no EMA, lr 0.02, grad_clip 150, oks_sigma 0.05,
# log-depth term.
model: nano
input_size: [256, 192]
epochs: 834
max_steps: 5000
batch_size: 4
base_lr: 0.32            # per 64 images -> 0.02 at batch 4
warmup_epochs: 20
ema: false
num_workers: 0
threads: 1
grad_clip: 150
augment: {enabled: false}
loss: {oks_sigma: 0.05, depth_space: log}
