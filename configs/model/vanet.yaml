# build_world_model("vanet", image_size, action_dim, **kwargs) (acvg_rl/models/registry.py)
name: vanet
kwargs: {}
