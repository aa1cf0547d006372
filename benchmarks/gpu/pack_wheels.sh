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
# MuJoCo Warp's kernel cache, where a device call's save_warpcache brought one back (setup.sh): into .w1
WC=${WARPCACHE:-.warpcache.tar.xz}; [ -f "$WC" ] && cp "$WC" .w1/warpcache.tar.xz
P1=3780000 P2=38000000  # bytes of parts 1 and 2 (part 3 is the rest): each call's carry under 64 MiB, the same slack in all three
head -c $P1 $A > .w1/warp.tar.xz.part01
tail -c +$((P1 + 1)) $A | head -c $P2 > .w2/warp.tar.xz.part02
tail -c +$((P1 + P2 + 1)) $A > .w3/warp.tar.xz.part03
sha256sum $A | cut -d' ' -f1 > .w1/warp.tar.xz.sha256
rm $A && du -sb .wm .w1 .w2 .w3
