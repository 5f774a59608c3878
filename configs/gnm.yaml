# GNM (the reference's gnm.yaml model: context 5, 5 waypoints, 1024-wide encodings, 85×64 images) trained on
# goal images of our datasets: the goal is the frame 0–20 label steps ahead, actions trained up to 10.
#   citywalker features DATASET --encoder pixels --set width=85 --set height=64
#   citywalker train configs/gnm.yaml "data.datasets=[DATASET]"
output_dir: runs/gnm
family: gnm
network: {context_size: 5, len_traj_pred: 5, learn_angle: true, obs_encoding_size: 1024, goal_encoding_size: 1024, image_size: [85, 64]}
goal_samples: {distance_steps: [0, 20], action_steps: [2, 10]}
data: {datasets: [datasets/mine], inputs: features, batch_size: 32, num_workers: 0, samples: {stride: 2}}
optim: {lr: 7.0e-4, weight_decay: 0.0, schedule: constant}
trainer: {max_epochs: 10, accelerator: cpu, devices: 1, precision: "32", logger: tensorboard}
