# overfit_nano160_lr01.yaml with the allocentric rotation head (everything else identical).
# (one scene of data/test320 = 25 images, nano 160x128, no augmentation, 2,500 steps, reference loss scales)
model: nano
input_size: [160, 128]
epochs: 417              # 25 images / batch 4 = 6 steps per epoch -> 2,502 steps, capped at 2,500
max_steps: 2500
batch_size: 4
base_lr: 0.16            # per 64 images -> 0.01 at batch 4 (4x overfit_nano160.yaml)
warmup_epochs: 20
ema: false               # evaluate the trained weights themselves
allocentric: true
num_workers: 0
threads: 1
augment: {enabled: false}
