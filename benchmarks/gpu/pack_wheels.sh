# Run here, not on the device: builds the ignored folders the GPU calls carry (benchmarks/README.md,
# "Device calls"). .wm: MuJoCo, MJX and the small wheels the GPU image lacks (Python 3.12). .w1-.w3: the
# installed warp-lang of this venv (Warp is pure Python around its own CUDA library, so a 3.11 install
# serves 3.12) minus examples, tests and the CPU compiler, as one xz archive in three parts; .w1 also
# carries the archive's sha256, which setup.sh checks before it unpacks.
set -e
PY=${PY:-.venv/bin/python}
rm -rf .wm .w1 .w2 .w3 && mkdir .wm .w1 .w2 .w3
$PY -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 -d .wm \
  --platform manylinux_2_28_x86_64 --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 --platform any \
  mujoco==4.1.0 mujoco-core==4.1.0 mujoco-mjx==4.1.0 mujoco-studio==4.1.0 mujoco-studio-wasm==4.1.0 \
  websockets glfw pyopengl etils trimesh tyro==1.0.17 docstring-parser typeguard tensorboardX
SITE=$($PY -c "import os, warp; print(os.path.dirname(os.path.dirname(warp.__file__)))")
A=$(mktemp -d)/warp.tar.xz
tar cf - -C $SITE --exclude=warp/examples --exclude=warp/tests --exclude=warp/bin/warp-clang.so \
  --exclude=__pycache__ warp $(cd $SITE && ls -d warp_lang-*.dist-info) | xz -9 -T0 > $A
# Parts 1 and 2 cut so that the three calls carry the same (the tree travels in each, MuJoCo Warp's
# kernel cache with it): .wm + part 1 = part 2 = part 3.
A_B=$(stat -c %s $A) WM_B=$(du -sb .wm | cut -f1)
P1=$(( (A_B - 2 * WM_B) / 3 )); P2=$(( WM_B + P1 ))
[ $P1 -gt 0 ] || { echo "pack_wheels.sh: .wm ($WM_B B) outweighs a third of warp's archive ($A_B B): cut .wm" >&2; exit 1; }
head -c $P1 $A > .w1/warp.tar.xz.part01
tail -c +$((P1 + 1)) $A | head -c $P2 > .w2/warp.tar.xz.part02
tail -c +$((P1 + P2 + 1)) $A > .w3/warp.tar.xz.part03
sha256sum $A | cut -d' ' -f1 > .w1/warp.tar.xz.sha256
rm $A && du -sb .wm .w1 .w2 .w3
# what each call carries: the tree (tracked files and untracked ones git does not ignore) and its folders
TREE=$(git ls-files -co --exclude-standard -z | xargs -0 stat -c %s | awk '{s += $1} END {print s}')
LIMIT=$(( 64 * 1024 * 1024 ))
for call in "1 .wm .w1" "2 .w2" "3 .w3"; do
  set -- $call; n=$1; shift
  B=$(( TREE + $(du -scb "$@" | tail -1 | cut -f1) ))
  echo "call $n: $B of $LIMIT B (tree $TREE B + $*)"
  [ $B -le $LIMIT ] || { echo "pack_wheels.sh: call $n's carry is over 64 MiB: the tree must shrink" >&2; exit 1; }
done
