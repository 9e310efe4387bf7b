# RoAM's TensorFlow release: data.path holds train_tfrecords/ and test_tfrecords/.
# For the raw layout (processed/{train,test}/date_*/...), set data.format=roam-raw and data.path=.../processed.
name: roam
format: roam-tfrecord
path: ???
dataset_dir: ${oc.env:ACVG_DATA_DIR,datasets}/roam_${data.image_size}px_s${data.frame_stride}
image_size: 64
frame_stride: 1
clip_length: 50
clip_gap: 10
num_train_frames: null
num_test_frames: null
action_noise: 0.0
