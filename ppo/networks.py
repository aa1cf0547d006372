"""Actor and critic networks and the Gaussian policy (SB3's MlpPolicy / MultiInputPolicy for Box
actions).

`network="mlp"`: separate actor and critic MLPs over the (normalised) observation vector.
`network="cnn"`, for observations that end with an image (the env's `image_shape`): SB3's
MultiInputPolicy. A CombinedExtractor (`ObservationEncoder`) sends the image through a NatureCNN
(Mnih et al. 2015: conv 32 8x8 /4, 64 4x4 /2, 64 3x3 /1, ReLU, then a ReLU dense layer of
`cnn_features` = 256) and joins its features with the vector part as it is; the encoder is shared
by actor and critic (SB3's default share_features_extractor=True, so the value loss trains it too)
and separate actor and critic MLPs follow it. Its parameters are kept with the actor's
(`params.actor = {'encoder': ..., 'head': ...}`).

Action bounding, one scheme for loss and environment alike (as SB3): the policy is an *unsquashed*
diagonal Gaussian N(mu(s), exp(log_std)); the raw sample u is what is stored and scored by the loss
(log-prob, entropy, ratio), and clip(u, -1, 1) is what the environment receives. The deterministic
policy used in evaluation is clip(mu(s), -1, 1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from ppo.config import PPOConfig

_ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {"tanh": jnp.tanh, "relu": jax.nn.relu}


class MLP(nn.Module):
  """Hidden layers with orthogonal init of gain sqrt(2), an output layer of gain `output_gain`
  (SB3 ortho_init: 0.01 for the action mean, 1 for the value), zero biases."""

  hidden_sizes: Sequence[int]
  output_size: int
  output_gain: float
  activation: str = "tanh"

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    act = _ACTIVATIONS[self.activation]
    for width in self.hidden_sizes:
      x = act(nn.Dense(width, kernel_init=nn.initializers.orthogonal(math.sqrt(2.0)))(x))
    return nn.Dense(self.output_size, kernel_init=nn.initializers.orthogonal(self.output_gain))(x)


NATURE_CNN = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
"""NatureCNN's convolutions as (features, kernel, stride), padding VALID."""


def conv_output_size(size: int, layers: Sequence[tuple[int, int, int]]) -> int:
  """Spatial size after the VALID convolutions `layers` (< 1: the image is too small)."""
  for _, kernel, stride in layers:
    size = (size - kernel) // stride + 1 if size >= kernel else 0
  return size


class Conv2D(nn.Module):
  """A VALID 2-D convolution, [N, H, W, Cin] -> [N, H', W', features], kernel [k, k, Cin, features].

  `impl` 'lax' is `lax.conv_general_dilated` (cuDNN on the GPU); 'patches' extracts the k x k
  patches and multiplies them by the kernel as one matrix product, the same function. 'auto'
  picks 'patches' on the CPU: inside the training loop's `lax.scan`, XLA:CPU computes a
  convolution's kernel gradient ~30x slower than outside a loop (measured: 19 s against 0.5 s for
  four 800-image minibatches of NatureCNN's first layer), while the patch product is as fast there
  as anywhere.
  """

  features: int
  kernel: int
  stride: int
  impl: str = "auto"

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    k, s = self.kernel, self.stride
    kernel = self.param("kernel", nn.initializers.orthogonal(math.sqrt(2.0)),
                        (k, k, x.shape[-1], self.features))
    bias = self.param("bias", nn.initializers.zeros, (self.features,))
    impl = self.impl if self.impl != "auto" else ("patches" if jax.default_backend() == "cpu" else "lax")
    dims = ("NHWC", "HWIO", "NHWC")
    if impl == "lax":
      y = jax.lax.conv_general_dilated(x, kernel, (s, s), "VALID", dimension_numbers=dims)
    elif impl == "patches":
      patches = jax.lax.conv_general_dilated_patches(x, (k, k), (s, s), "VALID", dimension_numbers=dims)
      # patch features are ordered (Cin, kh, kw)
      y = patches @ jnp.transpose(kernel, (2, 0, 1, 3)).reshape(-1, self.features)
    else:
      raise ValueError(f"Conv2D impl must be 'auto', 'lax' or 'patches', got {self.impl!r}")
    return y + bias


class ImageEncoder(nn.Module):
  """Convolutions (ReLU, VALID) and a ReLU dense layer: [N, H, W, C] -> [N, features]."""

  layers: Sequence[tuple[int, int, int]] = NATURE_CNN
  features: int = 256
  conv_impl: str = "auto"

  @nn.compact
  def __call__(self, image: jax.Array) -> jax.Array:
    x = image
    for width, kernel, stride in self.layers:
      x = jax.nn.relu(Conv2D(width, kernel, stride, self.conv_impl)(x))
    x = x.reshape(x.shape[0], -1)
    return jax.nn.relu(nn.Dense(self.features, kernel_init=nn.initializers.orthogonal(math.sqrt(2.0)))(x))


class ObservationEncoder(nn.Module):
  """[..., D] observations whose last H * W * C entries are an [H, W, C] image -> [..., F + V]:
  the image's CNN features, then the V = D - H * W * C vector entries unchanged (SB3's
  CombinedExtractor)."""

  image_shape: tuple[int, int, int]
  cnn_layers: Sequence[tuple[int, int, int]] = NATURE_CNN
  cnn_features: int = 256

  @nn.compact
  def __call__(self, obs: jax.Array) -> jax.Array:
    pixels = math.prod(self.image_shape)
    batch = obs.shape[:-1]
    flat = obs.reshape((-1, obs.shape[-1]))
    vector = flat[:, :flat.shape[-1] - pixels]
    image = flat[:, flat.shape[-1] - pixels:].reshape((-1,) + tuple(self.image_shape))
    features = jnp.concatenate([ImageEncoder(self.cnn_layers, self.cnn_features)(image), vector], -1)
    return features.reshape(batch + (features.shape[-1],))


@struct.dataclass
class PolicyParams:
  """`actor` and `critic` flax variables, and the state-independent `log_std` [A]."""

  actor: Any
  critic: Any
  log_std: jax.Array


@dataclasses.dataclass(frozen=True)
class Networks:
  """The actor-critic's modules: separate actor and critic heads (thesis §2.5, SB3 net_arch pi/vf),
  after an optional `encoder` shared by both (network='cnn')."""

  actor: nn.Module
  critic: nn.Module
  encoder: nn.Module | None = None

  def init(self, key: jax.Array, observation_size: int, log_std_init: jax.Array) -> PolicyParams:
    actor_key, critic_key = jax.random.split(key)
    dummy = jnp.zeros((observation_size,))
    log_std = jnp.full((self.actor.output_size,), log_std_init, jnp.float32)
    if self.encoder is None:
      return PolicyParams(self.actor.init(actor_key, dummy), self.critic.init(critic_key, dummy), log_std)
    encoder = self.encoder.init(jax.random.fold_in(key, 2), dummy)
    features = self.encoder.apply(encoder, dummy)
    actor = {"encoder": encoder, "head": self.actor.init(actor_key, features)}
    return PolicyParams(actor, self.critic.init(critic_key, features), log_std)

  def _inputs(self, params: PolicyParams, obs: jax.Array):
    """(actor head params, head input) for observations [..., D]."""
    if self.encoder is None:
      return params.actor, obs
    return params.actor["head"], self.encoder.apply(params.actor["encoder"], obs)

  def policy(self, params: PolicyParams, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Gaussian mean [..., A] and log-std [A] for normalised observations [..., D]."""
    head, x = self._inputs(params, obs)
    return self.actor.apply(head, x), params.log_std

  def value(self, params: PolicyParams, obs: jax.Array) -> jax.Array:
    """V(s) [...] for normalised observations [..., D]."""
    _, x = self._inputs(params, obs)
    return self.critic.apply(params.critic, x)[..., 0]


def make_networks(config: PPOConfig, action_size: int, image_shape: Sequence[int] | None = None) -> Networks:
  """The actor and critic of `config` (its `network`, `hidden_sizes`, `activation`, `cnn_layers`,
  `cnn_features`) for `action_size` actions; network='cnn' needs the env's `image_shape`. The trainer and
  a saved policy build their networks here from the same config."""
  network, activation = config.network, config.activation
  if network not in ("mlp", "cnn"):
    raise ValueError(f"network must be 'mlp' or 'cnn', got {network!r}")
  encoder = None
  if network == "cnn":
    if image_shape is None:
      raise ValueError("network='cnn' needs observations with an image (the env's image_shape is None; "
                       "a Panda task gives one with obs_mode='vision')")
    image_shape = tuple(int(v) for v in image_shape)
    cnn_layers = tuple(tuple(int(v) for v in layer) for layer in config.cnn_layers)
    if min(conv_output_size(image_shape[0], cnn_layers), conv_output_size(image_shape[1], cnn_layers)) < 1:
      raise ValueError(f"images of {image_shape[:2]} are too small for the convolutions {cnn_layers}")
    encoder = ObservationEncoder(image_shape, cnn_layers, int(config.cnn_features))
  hidden_sizes = tuple(config.hidden_sizes)
  return Networks(
      actor=MLP(hidden_sizes, action_size, output_gain=0.01, activation=activation),
      critic=MLP(hidden_sizes, 1, output_gain=1.0, activation=activation),
      encoder=encoder,
  )


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, x: jax.Array) -> jax.Array:
  """log N(x; mean, exp(log_std)^2 I) summed over the last axis: [..., A] -> [...]."""
  z = (x - mean) * jnp.exp(-log_std)
  return jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array, batch_shape: tuple[int, ...] = ()) -> jax.Array:
  """Entropy of the diagonal Gaussian, broadcast to `batch_shape`: sum(log_std + 0.5 log(2 pi e))."""
  entropy = jnp.sum(log_std + 0.5 * math.log(2 * math.pi * math.e), axis=-1)
  return jnp.broadcast_to(entropy, batch_shape)


def sample_action(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Raw Gaussian sample u [..., A] and its log-prob [...]; the environment gets `env_action(u)`."""
  u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
  return u, gaussian_log_prob(mean, log_std, u)


def env_action(u: jax.Array) -> jax.Array:
  """The bounded action sent to the environment: clip(u, -1, 1)."""
  return jnp.clip(u, -1.0, 1.0)
