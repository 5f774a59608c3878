# The paper's configuration (CityWalker, 2000 h of walking + driving video; REFERENCE.md §3):
# DINOv2 ViT-B/14 class tokens of 350×630 crops, 16 × 768 × 8 transformer, AdamW 2e-4, cosine over 10 epochs,
# batch 32 per process on 2 GPUs. Point data.root at your dataset (with its feature cache) and run, e.g.
#   citywalker train configs/citywalker_2000h.yaml data.datasets=[/data/citywalk] trainer.accelerator=gpu --devices 2
output_dir: runs/citywalker_2000h
model: {width: 768, depth: 16, heads: 8, ff_dim: 3072, dropout: 0.1, num_freqs: 6, mlp_dims: [256, 128, 64, 32]}
encoder: {name: dinov2-base, options: {}}
data: {datasets: [datasets/citywalk], batch_size: 32, num_workers: 8}
loss: {waypoint: 1.0, orientation: 5.0, arrival: 1.0, feature: 0.1}
optim: {lr: 2.0e-4, weight_decay: 0.01, schedule: cosine, warmup_steps: 0}
trainer: {max_epochs: 10, accelerator: auto, devices: 1, num_nodes: 1, precision: auto, seed: 0, logger: tensorboard}
