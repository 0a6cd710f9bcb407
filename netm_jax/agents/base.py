"""What DDPG and SAC share: the transition batch, action scaling, soft target updates."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array  # in the environment's units
    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array  # 1.0 where the episode truly ended (never, here: episodes are time limits)


@struct.dataclass
class ActionScale:
    centre: jax.Array
    half: jax.Array

    @classmethod
    def from_box(cls, low, high, size: int | None = None):
        """The box [low, high]; with ``low``/``high`` None, the unit box [-1, 1]^size."""
        low = -jnp.ones(size) if low is None else low
        high = jnp.ones(size) if high is None else high
        low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
        return cls(centre=(low + high) / 2, half=(high - low) / 2)

    def to_env(self, a):
        return self.centre + self.half * a

    def to_unit(self, a):
        return (a - self.centre) / self.half


def soft_update(target, online, tau: float):
    """theta' <- tau theta + (1 - tau) theta'."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


def weighted_mse(pred, target, weights):
    return jnp.mean(weights * (pred - target) ** 2)


def adam_step(params, opt_state, loss_fn, lr: float):
    """One Adam step of ``params`` on ``loss_fn(params)``: (params, optimiser state, loss)."""
    loss, grads = jax.value_and_grad(loss_fn)(params)
    updates, opt_state = optax.adam(lr).update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss


def actor_adam_step(state, loss_fn, lr: float):
    """One Adam step of ``state.actor_params`` on ``loss_fn(params)``, on the actor's optimiser
    state: (actor params, actor optimiser state, loss). Adam's moments do not depend on the step
    size, so behaviour cloning *before* learning may share them; a loss interleaved with the
    agent's own updates must not (the two gradients would mix in one moment estimate and each
    step would apply the other's direction at its own step size): use :func:`adam_step` with an
    optimiser state of its own."""
    return adam_step(state.actor_params, state.actor_opt, loss_fn, lr)
