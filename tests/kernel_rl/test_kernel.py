"""box_kernel (Boularias §5) against a double loop."""

import numpy as np
import pytest

import kernel_rl as kr
import kernel_rl_reference as ref


def test_box_kernel_matches_loop(rng):
  for _ in range(5):
    m, n, f = rng.integers(1, 12), rng.integers(1, 15), rng.integers(1, 6)
    qf = rng.integers(-2, 3, size=(m, f)).astype(np.float32)
    df = rng.integers(-2, 3, size=(n, f)).astype(np.float32)
    qt, dt = rng.integers(0, 2, m), rng.integers(0, 2, n)
    eps = ref.random_eps(rng, 0, 10)
    mask = rng.random(n) < 0.8
    got = np.asarray(kr.box_kernel(qf, qt, df, dt, eps, mask))
    np.testing.assert_array_equal(got, ref.box_kernel(qf, qt, df, dt, eps, mask))


def test_separate_bandwidths_and_types(rng):
  x = np.zeros((1, 3), np.float32)
  y = np.array([[1.0, 0, 0], [1.0, 0, 0]], np.float32)
  # distance 1 to both data; datum 0 is a grasp, datum 1 a push
  dt = np.array([kr.GRASP, kr.PUSH])
  assert np.asarray(kr.box_kernel(x, [kr.GRASP], y, dt, [1.0, 0.5])).tolist() == [[1.0, 0.0]]
  assert np.asarray(kr.box_kernel(x, [kr.PUSH], y, dt, [1.0, 0.5])).tolist() == [[0.0, 0.0]]
  assert np.asarray(kr.box_kernel(x, [kr.PUSH], y, dt, [0.0, 1.0])).tolist() == [[0.0, 1.0]]


def test_zero_bandwidth_matches_only_duplicates(rng):
  for _ in range(20):
    # large offsets and norms: the float32 distance identity must not lose the duplicates
    x = (rng.normal(size=(4, 256)) * 30 + rng.normal(size=256) * 300).astype(np.float32)
    # near-duplicates at distance ~8: far above the float32 resolution (~1) at these norms
    y = np.concatenate([x, x + 0.5 * rng.normal(size=x.shape).astype(np.float32)])
    k = np.asarray(kr.box_kernel(x, np.zeros(4, int), y, np.zeros(8, int), [0.0, 0.0]))
    np.testing.assert_array_equal(k, np.hstack([np.eye(4), np.zeros((4, 4))]))


def test_distances_survive_large_offsets(rng):
  """Within-cluster distances of ~1 on top of norms of ~1e4 stay accurate (centring)."""
  base = rng.normal(size=64) * 1e3
  x = (base + rng.normal(size=(20, 64))).astype(np.float32)
  d = np.linalg.norm(np.float64(x)[:, None] - np.float64(x)[None], axis=-1)
  eps = float(np.median(d[d > 0]))
  got = np.asarray(kr.box_kernel(x, np.zeros(20, int), x, np.zeros(20, int), [eps, eps]))
  margin = np.abs(d - eps) > 1e-3 * eps  # ignore float32 ties
  np.testing.assert_array_equal(got[margin], (d <= eps)[margin])


@pytest.mark.parametrize("bad, message", [
    (dict(eps=[-1.0, 1.0]), "eps"),
    (dict(eps=[1.0, 1.0, 1.0]), "eps"),
    (dict(eps=[np.nan, 1.0]), "eps"),
    (dict(qt=np.array([0, 2, 0])), "action types"),
    (dict(df=np.zeros((5, 4), np.float32)), "data_features"),
    (dict(dt=np.zeros(4, int)), "data_types"),
    (dict(qf=np.zeros(3, np.float32)), "query_features"),
])
def test_box_kernel_bad_input(bad, message):
  args = dict(qf=np.zeros((3, 2), np.float32), qt=np.zeros(3, int),
              df=np.zeros((5, 2), np.float32), dt=np.zeros(5, int), eps=[1.0, 1.0])
  args.update(bad)
  with pytest.raises(ValueError, match=message):
    kr.box_kernel(args["qf"], args["qt"], args["df"], args["dt"], args["eps"])


def test_candidate_kernel_in_blocks_matches_loop(rng):
  """The blocked build of the [N, K, N] kernel of U_t vs D_t, with blocks past s_t skipped."""
  n, k, f = 13, 3, 2
  a = ref.random_arrays(rng, n, k, f, t=int(rng.integers(1, n)))
  t = int(a["t"])
  eps = ref.random_eps(rng, 0, 6)
  data = kr.make_dataset(**a)
  for batch_size in (1, 4, 13):
    got = kr.candidate_kernel(data, eps, batch_size=batch_size)
    want = ref.candidate_kernel(a["features"], a["types"], a["candidate_mask"], a["executed"], t,
                                eps)
    np.testing.assert_array_equal(np.asarray(got), want)
