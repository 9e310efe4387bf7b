# Your own robot's logs in the png-csv layout (see acvg_rl/data/readers/png_csv.py): data.path is the folder.
name: png_csv
format: png-csv
path: ???
dataset_dir: ${oc.env:ACVG_DATA_DIR,datasets}/png_csv_${data.image_size}px_s${data.frame_stride}
image_size: 64
frame_stride: 1
clip_length: 50
clip_gap: 10
num_train_frames: null
num_test_frames: null
action_noise: 0.0
