# build_world_model("acpnet", image_size, action_dim, **kwargs) (acvg_rl/models/registry.py): the action tiled and
# joined with the image x_t at the content encoder's input (action_join=input; `+kwargs.action_join=bottleneck`
# joins it with the content features instead), held at a_(K-1) over the horizon (docs/baselines.md).
name: acpnet
kwargs: {}
