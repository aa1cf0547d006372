"""The CNN actor-critic (network='cnn') against a NumPy forward pass, its errors, and PPO training
and the saved policy's round trip with it on a vision task (native backend, small images)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs
import ppo
from ppo import checkpoint, normalization
from ppo.networks import NATURE_CNN, make_networks


def _conv_valid(x, kernel, bias, stride):
  """Naive NHWC convolution (VALID): x [N, H, W, Ci], kernel [k, k, Ci, Co]."""
  k = kernel.shape[0]
  n, h, w, _ = x.shape
  oh, ow = (h - k) // stride + 1, (w - k) // stride + 1
  out = np.zeros((n, oh, ow, kernel.shape[-1]))
  for i in range(oh):
    for j in range(ow):
      patch = x[:, i * stride:i * stride + k, j * stride:j * stride + k, :]
      out[:, i, j, :] = np.einsum("nhwc,hwco->no", patch, kernel) + bias
  return out


def _numpy_forward(encoder, head, obs, image_shape, layers, activation=np.tanh):
  """The encoder (NatureCNN-style convolutions, ReLU dense, then the vector part) and an MLP head."""
  pixels = int(np.prod(image_shape))
  vector, image = obs[:, :-pixels], obs[:, -pixels:].reshape((-1,) + image_shape)
  x = image
  enc = encoder["params"]["ImageEncoder_0"]
  for i, (_, _, stride) in enumerate(layers):
    conv = enc[f"Conv2D_{i}"]
    x = np.maximum(_conv_valid(x, np.asarray(conv["kernel"]), np.asarray(conv["bias"]), stride), 0)
  x = x.reshape(len(x), -1)
  dense = enc["Dense_0"]
  x = np.maximum(x @ np.asarray(dense["kernel"]) + np.asarray(dense["bias"]), 0)
  x = np.concatenate([x, vector], -1)
  mlp = head["params"]
  names = sorted(mlp, key=lambda s: int(s.split("_")[1]))
  for name in names[:-1]:
    x = activation(x @ np.asarray(mlp[name]["kernel"]) + np.asarray(mlp[name]["bias"]))
  return x @ np.asarray(mlp[names[-1]]["kernel"]) + np.asarray(mlp[names[-1]]["bias"])


def test_cnn_matches_a_numpy_forward_pass(rng):
  """Actor and critic heads over one shared encoder, against NumPy."""
  image_shape, layers = (20, 18, 3), ((4, 5, 2), (6, 3, 2))
  config = ppo.PPOConfig(hidden_sizes=(7,), network="cnn", cnn_layers=layers, cnn_features=9)
  networks = make_networks(config, 2, image_shape)
  size = 4 + int(np.prod(image_shape))
  params = networks.init(jax.random.PRNGKey(int(rng.integers(1 << 30))), size, 0.0)
  shift = lambda tree: jax.tree.map(lambda x: x + 0.1, tree)  # non-zero biases and heads
  params = params.replace(actor=shift(params.actor), critic=shift(params.critic))
  assert set(params.actor) == {"encoder", "head"} and "encoder" not in params.critic
  obs = rng.normal(size=(3, size)).astype(np.float32)
  encoder = params.actor["encoder"]
  mean, _ = networks.policy(params, jnp.asarray(obs))
  np.testing.assert_allclose(mean, _numpy_forward(encoder, params.actor["head"], obs, image_shape, layers),
                             rtol=2e-4, atol=2e-5)
  value = networks.value(params, jnp.asarray(obs))
  np.testing.assert_allclose(value, _numpy_forward(encoder, params.critic, obs, image_shape, layers)[:, 0],
                             rtol=2e-4, atol=2e-5)
  # Leading batch axes [T, B, D] and a single observation [D] give the same numbers.
  stacked, _ = networks.policy(params, jnp.asarray(obs).reshape(1, 3, size))
  np.testing.assert_allclose(stacked[0], mean, rtol=1e-6)
  np.testing.assert_allclose(networks.policy(params, jnp.asarray(obs[1]))[0], mean[1], rtol=1e-5)


def test_the_value_gradient_reaches_the_shared_encoder(rng):
  """The critic's gradient flows into the actor's encoder, and equals NumPy's central difference.
  Positive pixels and encoder weights keep every ReLU on, so the gradient cannot vanish by chance
  (with random signs, a tiny network can have every unit on the path off for all its inputs)."""
  image_shape, layers = (20, 18, 3), ((4, 5, 2), (6, 3, 2))
  config = ppo.PPOConfig(hidden_sizes=(7,), network="cnn", cnn_layers=layers, cnn_features=9)
  networks = make_networks(config, 2, image_shape)
  size, pixels = 4 + int(np.prod(image_shape)), int(np.prod(image_shape))
  params = networks.init(jax.random.PRNGKey(int(rng.integers(1 << 30))), size, 0.0)
  positive = lambda path, x: 0.1 * jnp.abs(x) if path[-1].key == "kernel" else jnp.full_like(x, 0.05)
  encoder = jax.tree_util.tree_map_with_path(positive, params.actor["encoder"])
  params = params.replace(actor={**params.actor, "encoder": encoder})
  obs = rng.normal(size=(3, size)).astype(np.float32)
  obs[:, -pixels:] = np.abs(obs[:, -pixels:])
  grads = jax.grad(lambda p: networks.value(p, jnp.asarray(obs)).sum())(params)
  kernel = np.asarray(encoder["params"]["ImageEncoder_0"]["Conv2D_0"]["kernel"], np.float64)
  direction = rng.normal(size=kernel.shape)
  def numpy_value(k):
    moved = jax.tree.map(np.asarray, encoder)
    moved["params"]["ImageEncoder_0"]["Conv2D_0"]["kernel"] = k
    return _numpy_forward(moved, params.critic, obs.astype(np.float64), image_shape, layers)[:, 0].sum()
  h = 1e-4
  expected = (numpy_value(kernel + h * direction) - numpy_value(kernel - h * direction)) / (2 * h)
  got = float(np.sum(np.asarray(grads.actor["encoder"]["params"]["ImageEncoder_0"]["Conv2D_0"]["kernel"])
                     * direction))
  assert abs(expected) > 1e-6  # far above the difference's error (~1e-8), so a stopped gradient fails
  np.testing.assert_allclose(got, expected, rtol=2e-3, atol=1e-7)


def test_make_networks_errors():
  with pytest.raises(ValueError, match="image_shape is None"):
    make_networks(ppo.PPOConfig(network="cnn"), 2)
  with pytest.raises(ValueError, match="too small"):
    make_networks(ppo.PPOConfig(network="cnn"), 2, image_shape=(32, 64, 3))  # NatureCNN needs >= 36 pixels
  with pytest.raises(ValueError, match="network must be"):
    make_networks(ppo.PPOConfig(network="transformer"), 2)
  env = mjx_envs.make("point_reach")
  with pytest.raises(ValueError, match="image_shape is None"):
    ppo.make_train(env, ppo.PPOConfig(num_envs=2, n_steps=4, num_minibatches=1, network="cnn"), 8)
  with pytest.raises(ValueError, match="network must be one of"):
    ppo.make_train(env, ppo.PPOConfig(num_envs=2, n_steps=4, num_minibatches=1, network="vit"), 8)


def _vision_env():
  return mjx_envs.make("vision_extraction_any", backend="native", image_size=(36, 40), episode_length=6)


def test_cnn_policy_round_trip(tmp_path):
  env = _vision_env()
  networks = make_networks(ppo.PPOConfig(hidden_sizes=(16,), network="cnn", cnn_layers=NATURE_CNN, cnn_features=32),
                           env.action_size, env.image_shape)
  params = networks.init(jax.random.PRNGKey(1), env.observation_size, 0.0)
  obs = jax.jit(env.reset)(jax.random.PRNGKey(5)).obs
  stats = normalization.update_stats(normalization.init_stats(32), jnp.stack([obs, 2 * obs]))
  meta = {"task": "vision_extraction_any",
          "task_options": {"backend": "native", "image_size": [36, 40], "episode_length": 6},
          "observation_size": env.observation_size, "action_size": env.action_size,
          "hidden_sizes": [16], "activation": "tanh", "network": "cnn",
          "image_shape": list(env.image_shape), "cnn_layers": [list(l) for l in NATURE_CNN],
          "cnn_features": 32, "normalize_observations": True}
  checkpoint.save_policy(tmp_path / "p.msgpack", params, stats, meta)
  policy = ppo.load_policy(tmp_path / "p.msgpack")
  assert policy.make_env().image_shape == env.image_shape
  mean, _ = networks.policy(params, normalization.normalize(stats, obs))
  np.testing.assert_allclose(policy.act(obs), jnp.clip(mean, -1, 1), rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_ppo_trains_a_cnn_on_a_vision_task():
  """Two PPO updates of the CNN on a vision task: finite losses, the vector part normalised, the
  encoder's weights moved (about a minute on 2 cores: the env step with rendering and the CNN's
  gradients compile)."""
  env = _vision_env()
  config = ppo.PPOConfig(num_envs=2, n_steps=6, n_epochs=2, num_minibatches=2, network="cnn",
                         hidden_sizes=(16,), cnn_features=32)
  trainer = ppo.make_train(env, config, total_steps=24)
  key = jax.random.PRNGKey(0)
  state, metrics = jax.jit(trainer.train)(key, ppo.HParams(learning_rate=1e-3))
  for name in ("losses/policy_loss", "losses/value_loss", "losses/approx_kl"):
    assert np.all(np.isfinite(np.asarray(metrics[name]))), name
  assert state.obs_stats.mean.shape == (32,)  # the robot part only; pixels are not normalised
  initial = jax.jit(trainer.init)(key, ppo.HParams()).params
  conv = lambda p: np.asarray(p.actor["encoder"]["params"]["ImageEncoder_0"]["Conv2D_0"]["kernel"])
  assert not np.allclose(conv(state.params), conv(initial))  # the encoder learnt


def test_conv_implementations_agree_in_value_and_gradient():
  """'lax' (the GPU's cuDNN path) and 'patches' (the CPU's) are the same function."""
  from ppo.networks import ImageEncoder

  image = jax.random.uniform(jax.random.PRNGKey(3), (5, 37, 41, 4))
  lax_enc = ImageEncoder(NATURE_CNN, 16, conv_impl="lax")
  patch_enc = ImageEncoder(NATURE_CNN, 16, conv_impl="patches")
  params = lax_enc.init(jax.random.PRNGKey(4), image)
  loss = lambda enc: lambda p, x: jnp.sum(jnp.sin(enc.apply(p, x)))
  np.testing.assert_allclose(patch_enc.apply(params, image), lax_enc.apply(params, image), rtol=1e-4,
                             atol=1e-5)
  for a, b in zip(jax.tree.leaves(jax.grad(loss(lax_enc))(params, image)),
                  jax.tree.leaves(jax.grad(loss(patch_enc))(params, image))):
    np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-4)
  with pytest.raises(ValueError, match="impl"):
    ImageEncoder(NATURE_CNN, 16, conv_impl="fft").init(jax.random.PRNGKey(0), image)
