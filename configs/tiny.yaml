# A tiny run on the synthetic task: checks an installation end to end on one CPU in about a minute.
#   citywalker train configs/tiny.yaml
output_dir: runs/tiny
model: {width: 64, depth: 2, heads: 4, ff_dim: 128, dropout: 0.1}
encoder: {name: tiny, options: {dim: 32}}
synthetic: {train: 1024, val: 256, batch_size: 32}
optim: {lr: 1.0e-3, weight_decay: 0.01, schedule: cosine}
trainer: {max_epochs: 5, accelerator: cpu, devices: 1, precision: "32", logger: tensorboard, log_every_n_steps: 10}
