# The embedded EgoCorridor world (no download): recorded once with its scripted controller, then cached.
name: embedded
format: gym
path: acvg_rl/EgoCorridor-v0
dataset_dir: ${oc.env:ACVG_DATA_DIR,datasets}/ego_corridor_${data.image_size}px_${data.num_train_frames}f_s${data.frame_stride}
image_size: 64
frame_stride: 1
clip_length: 50
clip_gap: 10
num_train_frames: 20000
num_test_frames: 4000
action_noise: 0.0     # sigma of N(0, sigma) noise added to training actions
