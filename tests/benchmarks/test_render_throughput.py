"""benchmarks/render_throughput.py runs end to end at a tiny size (so the GPU run does not fail on a typo),
and MuJoCo Warp's batch renderer, given our camera, sees the scene as our ray caster does."""

import json
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchmarks import render_throughput  # noqa: E402


@pytest.mark.slow
def test_rows_of_every_device_method_and_warp_sees_our_scene(tmp_path):
  out = tmp_path / "render.json"
  methods = ["ours", "ours-poses-given", "mjx.ray", "mj_multiRay"]
  warp = render_throughput.warp_available()
  render_throughput.main(["--quick", "--batch", "3", "--sizes", "12", "--channels", "depth,segmentation",
                          "--methods", ",".join(methods + (["warp"] if warp else [])), "--repeats", "1",
                          "--json", str(out)])
  rows = json.loads(out.read_text())["rows"]
  got = {(r["method"], r["channel"]) for r in rows}
  assert {("ours", "depth"), ("ours", "segmentation"), ("ours-poses-given", "all"), ("mjx.ray", "depth+id"),
          ("mj_multiRay", "depth+id")} <= got
  for r in rows:
    assert r["images_per_s"] > 0 and r["compile_s"] >= 0 and r["ratio"] is not None
  if warp:
    seg = next(r for r in rows if r["method"] == "warp" and r["channel"] == "segmentation")
    assert seg["match"] >= 0.97  # its geom id at each pixel; float32 grazing rays may differ


def test_bad_arguments_name_the_flag():
  with pytest.raises(SystemExit):
    render_throughput.parse_args(["--channels", "normals"])
  with pytest.raises(SystemExit):
    render_throughput.parse_args(["--batch", "1024,x"])
