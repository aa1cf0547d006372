# Sourced by each GPU call (benchmarks/gpu/*.sh, run from the repository root on the device machine).
# What the GPU image lacks travels in ignored folders built by pack_wheels.sh (64 MiB a call, back to back
# while the machine is warm; benchmarks/README.md "Device calls"): .wm (MuJoCo, MJX and the small wheels)
# with .w1 in the first call, then .w2, then .w3 (MuJoCo Warp's archive in three parts):
# each call copies what it carries to /tmp/stage (which outlives the call), unpacks MuJoCo Warp once all
# parts of its xz archive are there, installs the staged wheels into /tmp/site, and defines `pack`.
S=/tmp/stage; mkdir -p $S /tmp/site
for d in .w1 .w2 .w3 .wm; do [ -d $d ] && cp -rn $d/* $S/; done
# MuJoCo Warp's archive comes in parts over several calls: unpack it only once the parts' checksum is the
# one staged with the first, so that a partial archive never leaves a broken /tmp/site/warp behind.
if [ -f $S/warp.tar.xz.sha256 ] && [ ! -d /tmp/site/warp ] &&
   [ "$(cat $S/warp.tar.xz.part0* | sha256sum | cut -d' ' -f1)" = "$(cat $S/warp.tar.xz.sha256)" ]; then
  cat $S/warp.tar.xz.part0* | xz -d | tar x -C /tmp/site && echo "warp unpacked"
fi
ls $S/*.whl >/dev/null 2>&1 && python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $S/*.whl
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
if [ -f $S/anchor/mjx_panda.xml ] && [ -d /tmp/site/mujoco_playground ]; then
  P=/tmp/site/mujoco_playground/external_deps/mujoco_menagerie/franka_emika_panda; mkdir -p $P && cp $S/anchor/mjx_panda.xml $P/
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
python3 -c "import mujoco, warp; print('mujoco', mujoco.__version__, 'warp', warp.__version__)" 2>&1 | tail -1
R=$OUT/r; mkdir -p $R
pack() {  # the small files of every run under /tmp/runs (not checkpoints) and $R, into one tar
  (cd /tmp && find runs -name config.json -o -name summary.json -o -name metrics.npz -o -name curves.png | tar cf $R/runs.tar -T - ) 2>/dev/null
  tar czf $OUT/.results.tgz -C $OUT r && mv $OUT/.results.tgz $OUT/results.tgz  # whole or none
}
# pack every $1 seconds in the background, so that a call the device tool cuts still brings the curves;
# stop_autopack lets a pack in progress finish (checked each second) so that no two packs ever overlap
autopack() {
  rm -f /tmp/autopack.stop
  ( while :; do for _ in $(seq ${1:-30}); do [ -e /tmp/autopack.stop ] && exit; sleep 1; done; pack; done ) &
  AUTOPACK=$!
}
stop_autopack() { touch /tmp/autopack.stop; wait $AUTOPACK 2>/dev/null; }
