# Sourced by each GPU call (benchmarks/gpu/*.sh, run from the repository root on the device machine).
# What the GPU image lacks travels in ignored folders built by pack_wheels.sh (64 MiB a call, back to back
# while the machine is warm; benchmarks/README.md "Device calls"): .wm (MuJoCo, MJX and the small wheels)
# with .w1 in the first call, then .w2, then .w3 (MuJoCo Warp's archive in three parts):
# each call copies what it carries to /tmp/stage (which outlives the call), unpacks MuJoCo Warp once all
# parts of its xz archive are there, installs the staged wheels into /tmp/site, and defines `pack`.
G=${GPU_TMP:-/tmp}  # what outlives a call (tests point it elsewhere)
S=$G/stage; mkdir -p $S $G/site
for d in .w1 .w2 .w3 .wm; do [ -d $d ] && cp -rn $d/* $S/; done
# MuJoCo Warp's archive comes in parts over several calls: unpack it only once the parts' checksum is the
# one staged with the first, so that a partial archive never leaves a broken /tmp/site/warp behind.
if [ -f $S/warp.tar.xz.sha256 ] && [ ! -d $G/site/warp ] &&
   [ "$(cat $S/warp.tar.xz.part0* | sha256sum | cut -d' ' -f1)" = "$(cat $S/warp.tar.xz.sha256)" ]; then
  cat $S/warp.tar.xz.part0* | xz -d | tar x -C $G/site && echo "warp unpacked"
fi
# MuJoCo Warp's compiled kernels (a lease's first Warp call builds them: 138-186 s on an H100 or H200,
# then 31-71 s a call): the tracked benchmarks/gpu/warpcache.tar.xz, a cache that an earlier lease's
# `save_warpcache` brought back, travels with the tree (a new checkout lost an ignored one) and is
# unpacked once, whole or not at all; Warp builds any kernel it lacks, as without one.
export WARP_CACHE_PATH=$G/warpcache
WC=benchmarks/gpu/warpcache.tar.xz
if [ -f $WC ] && [ ! -d $WARP_CACHE_PATH ]; then
  D=$(mktemp -d $G/warpcache.XXXX)
  tar xJf $WC -C $D 2>/dev/null && [ -d $D/warpcache ] && mv $D/warpcache $WARP_CACHE_PATH &&
    echo "warp kernel cache unpacked"
  rm -rf $D
fi
save_warpcache() {  # this machine's kernel cache into $OUT, to replace $WC where it grew (benchmarks/README.md)
  [ -d $WARP_CACHE_PATH ] || return 0
  XZ_OPT=-T0 tar cJf $OUT/warpcache.tar.xz.partial -C $G warpcache && mv $OUT/warpcache.tar.xz.partial $OUT/warpcache.tar.xz
}
ls $S/*.whl >/dev/null 2>&1 && python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target $G/site $S/*.whl
export PYTHONPATH=$G/site:$PWD PYTHONUNBUFFERED=1
if [ -f $S/anchor/mjx_panda.xml ] && [ -d $G/site/mujoco_playground ]; then
  P=$G/site/mujoco_playground/external_deps/mujoco_menagerie/franka_emika_panda; mkdir -p $P && cp $S/anchor/mjx_panda.xml $P/
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
python3 -c "import mujoco, warp; print('mujoco', mujoco.__version__, 'warp', warp.__version__)" 2>&1 | tail -1
R=$OUT/r; mkdir -p $R
# this call's run folders: /tmp outlives a call, and a run folder that holds a run refuses another
# (ppo.run_dir), so a second call's grid of the same task under one /tmp/runs/<backend> failed at once
mkdir -p $G/runs && RUNS=$(mktemp -d $G/runs/$(date +%s)-XXXX)
pack() {  # the small files of this call's runs (not checkpoints) and $R, into one tar
  (cd $RUNS && find . -name config.json -o -name summary.json -o -name metrics.npz -o -name curves.png | tar cf $R/runs.tar -T - ) 2>/dev/null
  tar czf $OUT/.results.tgz -C $OUT r && mv $OUT/.results.tgz $OUT/results.tgz  # whole or none
}
# pack every $1 seconds in the background, so that a call the device tool cuts still brings the curves;
# stop_autopack lets a pack in progress finish (checked each second) so that no two packs ever overlap
autopack() {
  rm -f $G/autopack.stop
  ( while :; do for _ in $(seq ${1:-30}); do [ -e $G/autopack.stop ] && exit; sleep 1; done; pack; done ) &
  AUTOPACK=$!
}
stop_autopack() { touch $G/autopack.stop; wait $AUTOPACK 2>/dev/null; }
