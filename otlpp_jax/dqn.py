"""The paper's Deep Q-Network ("Deep Q-Network Parameters"; Background, Eq. for L(theta)).

An MLP 12 -> 3 x 512 ReLU -> 11 written as explicit matmuls over a tuple-of-layers params
pytree, so that `jax.vmap` over a leading seed axis lowers each layer to one batched
dot_general (the layout that keeps many seeds near the matmul roofline).
"""

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from otlpp_jax import task, transfer
from otlpp_jax.replay import Transition


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """The paper's DQN hyperparameters under CleanRL's names (a static pytree: jit/vmap-safe).

    `exploration_steps` is the length of the linear epsilon decay in env steps;
    `target_network_frequency` counts updates; every `train_frequency` env steps the learner
    takes `gradient_steps` updates (SB3's `train_freq`/`gradient_steps`; the paper's one update
    a step is 1/1, and K/K keeps its update count while one call in real HFO does K of them);
    `frozen_layers` freezes the first k layers (the paper's optional weight freezing after
    parameter sharing).
    """

    learning_rate: float = 2.5e-4
    gamma: float = 0.995
    batch_size: int = 64
    buffer_size: int = 250_000
    learning_starts: int = 12_500
    start_e: float = 0.8
    end_e: float = 0.05
    exploration_steps: int = 100_000
    target_network_frequency: int = 500
    train_frequency: int = 1
    gradient_steps: int = 1
    hidden_sizes: tuple[int, ...] = (512, 512, 512)
    num_features: int = task.NUM_FEATURES
    num_actions: int = task.NUM_ACTIONS
    frozen_layers: int = 0

    def __post_init__(self):
        checks = {
            "learning_rate": self.learning_rate > 0,
            "gamma": 0 <= self.gamma <= 1,
            "batch_size": self.batch_size >= 1,
            "buffer_size": self.buffer_size >= 1,
            "learning_starts": 1 <= self.learning_starts <= self.buffer_size,
            "start_e": 0 <= self.start_e <= 1,
            "end_e": 0 <= self.end_e <= 1,
            "exploration_steps": self.exploration_steps >= 1,
            "target_network_frequency": self.target_network_frequency >= 1,
            "train_frequency": self.train_frequency >= 1,
            "gradient_steps": self.gradient_steps >= 1,
            "hidden_sizes": all(h >= 1 for h in self.hidden_sizes),
            "num_features": self.num_features >= 1,
            "num_actions": self.num_actions >= 1,
            "frozen_layers": 0 <= self.frozen_layers <= self.num_layers,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            shown = ", ".join(f"{name}={getattr(self, name)!r}" for name in bad)
            raise ValueError(
                f"invalid DQNConfig: {shown} (need learning_rate > 0, gamma in [0, 1], "
                "1 <= learning_starts <= buffer_size, epsilons in [0, 1], positive sizes and "
                f"frequencies, 0 <= frozen_layers <= {self.num_layers})"
            )

    @property
    def num_layers(self):
        return len(self.hidden_sizes) + 1

    @property
    def layer_sizes(self):
        return (self.num_features, *self.hidden_sizes, self.num_actions)


@struct.dataclass
class TrainState:
    """Online and target params, Adam state and the number of gradient updates taken."""

    params: tuple
    target_params: tuple
    opt_state: Any  # optax's Adam state (optax.OptState, whose forward refs pdoc cannot read)
    update_step: jax.Array


def init_params(key, config):
    """Weights and biases uniform in +-1/sqrt(fan_in) ("Deep Q-Network Parameters").

    One uniform draw for the whole network, sliced per layer (one PRNG kernel to compile).
    """
    sizes = config.layer_sizes
    shapes = [((a, b), (b,)) for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
    total = sum(math.prod(w) + math.prod(b) for w, b in shapes)
    noise = jax.random.uniform(key, (total,), jnp.float32, -1.0, 1.0)
    params, start = [], 0
    for (w_shape, b_shape), fan_in in zip(shapes, sizes[:-1], strict=True):
        bound = 1.0 / math.sqrt(fan_in)
        layer = {}
        for name, shape in (("kernel", w_shape), ("bias", b_shape)):
            size = math.prod(shape)
            layer[name] = bound * noise[start : start + size].reshape(shape)
            start += size
        params.append(layer)
    return tuple(params)


def make_optimizer(config):
    """Adam at the paper's learning rate, with the first `frozen_layers` layers masked out."""
    return transfer.freeze(optax.adam(config.learning_rate), config.frozen_layers)


def init(key, config, params=None):
    """A fresh train state (target = a copy of online); pass `params` to start from transfer.

    The target is a separate buffer so callers may donate the train state to a jitted update.
    """
    params = init_params(key, config) if params is None else params
    return TrainState(
        params=params,
        target_params=jax.tree.map(jnp.copy, params),
        opt_state=make_optimizer(config).init(params),
        update_step=jnp.int32(0),
    )


def q_values(params, obs):
    """Q(s, .) for obs of shape (..., num_features): ReLU between all layers, linear output."""
    x = obs
    for i, layer in enumerate(params):
        x = x @ layer["kernel"] + layer["bias"]
        if i < len(params) - 1:
            x = jax.nn.relu(x)
    return x


def epsilon(step, config):
    """Linear decay from start_e to end_e over exploration_steps env steps, then constant."""
    frac = jnp.clip(jnp.asarray(step, jnp.float32) / config.exploration_steps, 0.0, 1.0)
    return config.start_e + frac * (config.end_e - config.start_e)


def greedy(params, obs):
    """argmax_a Q(s, a): the derived policy (Fig. 1 line 12)."""
    return jnp.argmax(q_values(params, obs), axis=-1).astype(jnp.int32)


def exploration(key, eps, shape, num_actions):
    """Epsilon-greedy's draws from `key`: whether to explore (uniform < eps) and the random
    action, each of `shape`."""
    explore_key, action_key = jax.random.split(key)
    random_action = jax.random.randint(action_key, shape, 0, num_actions, jnp.int32)
    return jax.random.uniform(explore_key, shape) < eps, random_action


def act(key, params, obs, eps):
    """Epsilon-greedy action(s) for obs of shape (..., num_features) (Fig. 1 line 6)."""
    q = q_values(params, obs)
    explore, random_action = exploration(key, eps, q.shape[:-1], q.shape[-1])
    return jnp.where(explore, random_action, jnp.argmax(q, axis=-1).astype(jnp.int32))


@jax.custom_batching.custom_vmap
def sync_target(sync, params, target_params):
    """`params` if `sync` else `target_params` (the periodic target copy), as a lax.cond.

    Under vmap a batched predicate would turn lax.cond into a select that rewrites every
    target weight on every update; the batching rule below keeps one cond on "any seed syncs"
    and selects per seed only inside it (once per target_network_frequency updates).
    """
    return jax.lax.cond(sync, lambda: params, lambda: target_params)


@sync_target.def_vmap
def _sync_target_vmap(axis_size, in_batched, sync, params, target_params):
    def batched(x, is_batched):
        return x if is_batched else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))

    sync = batched(sync, in_batched[0])
    params = jax.tree.map(batched, params, in_batched[1])
    target_params = jax.tree.map(batched, target_params, in_batched[2])

    def select():
        return jax.tree.map(
            lambda p, t: jnp.where(sync.reshape(-1, *([1] * (p.ndim - 1))), p, t),
            params,
            target_params,
        )

    out = jax.lax.cond(jnp.any(sync), select, lambda: target_params)
    return out, jax.tree.map(lambda _: True, out)


def td_loss(params, target_params, batch, gamma):
    """Mean squared TD error; terminal transitions do not bootstrap, truncated ones do."""
    next_q = jnp.max(q_values(target_params, batch.next_obs), axis=-1)
    bootstrap = 1.0 - batch.terminated.astype(jnp.float32)
    target = jax.lax.stop_gradient(batch.reward + gamma * bootstrap * next_q)
    q = q_values(params, batch.obs)
    q_taken = jnp.take_along_axis(q, batch.action[..., None].astype(jnp.int32), axis=-1)[..., 0]
    return jnp.mean((target - q_taken) ** 2)


def update(train_state, batch: Transition, config):
    """One Adam step on a replay batch, then the target sync every target_network_frequency.

    Returns (new train state, loss). `jax.vmap(update, in_axes=(0, 0, None))` over states and
    batches stacked on a leading seed axis runs all seeds as batched matmuls.
    """
    loss, grads = jax.value_and_grad(td_loss)(
        train_state.params, train_state.target_params, batch, config.gamma
    )
    updates, opt_state = make_optimizer(config).update(
        grads, train_state.opt_state, train_state.params
    )
    params = optax.apply_updates(train_state.params, updates)
    update_step = train_state.update_step + 1
    target_params = sync_target(
        update_step % config.target_network_frequency == 0, params, train_state.target_params
    )
    new_state = TrainState(
        params=params, target_params=target_params, opt_state=opt_state, update_step=update_step
    )
    return new_state, loss


def update_flops(config):
    """Matmul FLOPs of one update: online forward + backward (no input grad), target forward."""
    sizes = config.layer_sizes
    forward = sum(2 * config.batch_size * a * b for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    first_input_grad = 2 * config.batch_size * sizes[0] * sizes[1]
    return forward + 2 * forward - first_input_grad + forward
