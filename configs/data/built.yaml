# A dataset folder already built with `python -m acvg_rl.data build`: data.path is that folder.
name: built
format: built
path: ???
dataset_dir: ${data.path}
image_size: 64        # must match the built dataset (checked)
frame_stride: 1
clip_length: 50
clip_gap: 10
num_train_frames: null
num_test_frames: null
action_noise: 0.0
