# ViNT (the reference's vint.yaml model: context 5, 5 waypoints, EfficientNet-B0 tokens of 512, 4 layers × 4
# heads, 85×64 images) trained on goal images of our datasets: goals 0–20 label steps ahead, actions up to 10.
#   citywalker features DATASET --encoder pixels --set width=85 --set height=64
#   citywalker train configs/vint.yaml "data.datasets=[DATASET]"
output_dir: runs/vint
family: vint
network: {context_size: 5, len_traj_pred: 5, learn_angle: true, obs_encoding_size: 512, mha_num_attention_heads: 4, mha_num_attention_layers: 4, mha_ff_dim_factor: 4, image_size: [85, 64]}
goal_samples: {distance_steps: [0, 20], action_steps: [0, 10]}
data: {datasets: [datasets/mine], inputs: features, batch_size: 32, num_workers: 0, samples: {stride: 2}}
optim: {lr: 5.0e-4, weight_decay: 0.01, schedule: cosine, warmup_steps: 100}
trainer: {max_epochs: 10, accelerator: cpu, devices: 1, precision: "32", logger: tensorboard}
