# Second GPU call of a lease (carry .w2): stage Warp's second part and report what the image has.
source benchmarks/gpu/setup.sh
python3 -m pip list 2>/dev/null | grep -i -E "^(jax|jaxlib|flax|optax|numpy|scipy|rich|msgpack|tensorboard|typing.extensions|pyyaml|treescope|orbax|tensorstore|pillow|matplotlib|absl|etils|ml.collections|tqdm|lxml) "
ls -la $S | head -40  # setup.sh's staging folder (under GPU_TMP)
