"""The GAIL discriminator D(s, a) -> [0, 1], functional (init / update / reward / accuracy).

    disc = gail.init(key, obs_size, action_size, DiscConfig())
    disc, info = gail.update(disc, positives, negatives)   # positives: expert-like (s, a), negatives: generator's
    r = gail.reward(disc, obs, action)                     # the generator's reward, -log(1 - D(s, a))

D is a three-layer fully connected network (two hidden layers and the output), as in the paper
(section 3.1.1). Its objective is binary cross-entropy with positives labelled 1 (the
demonstrations and the learner's successful transitions) and the generator's samples labelled 0:

    L_D = -mean_pos log D(s, a) - mean_neg log(1 - D(s, a))   [+ lambda * gradient penalty]

The optional gradient penalty (off by default: ``grad_penalty = 0``) is the WGAN-GP form used by
Discriminator-Actor-Critic (Kostrikov et al. 2019): lambda * mean((||grad_x logit(x)|| - 1)^2) at
random interpolates x between positive and negative inputs; it keeps D smooth when it starts to
separate the two sets perfectly.

The generator's reward is r = -log(1 - D(s, a)) = softplus(logit(s, a)): non-negative, and its
gradient does not vanish while D still rejects the generator (D near 0), which is where a fresh
generator starts. (log D - log(1 - D), the other common choice, is the logit itself; with fixed
100-step episodes and no terminal states the survival bias that separates them does not arise.)
Inputs are the raw observation and the action in the environment's units: both are metres or
metres per step, of comparable scale.
"""

from __future__ import annotations

from typing import Any, Tuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from netm_jax.gail.config import DiscConfig


class Discriminator(nn.Module):
    hidden: Tuple[int, ...]

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        for h in self.hidden:
            x = nn.tanh(nn.Dense(h)(x))
        return nn.Dense(1)(x)[..., 0]  # the logit; D = sigmoid(logit)


@struct.dataclass
class DiscState:
    params: Any
    opt_state: Any
    steps: jax.Array
    config: DiscConfig = struct.field(pytree_node=False)


def init(key, obs_size: int, action_size: int, config: DiscConfig = DiscConfig()) -> DiscState:
    params = Discriminator(config.hidden).init(key, jnp.zeros((1, obs_size)), jnp.zeros((1, action_size)))
    return DiscState(params, optax.adam(config.lr).init(params), jnp.zeros((), jnp.int32), config)


def logit(state: DiscState, params, obs, action):
    return Discriminator(state.config.hidden).apply(params, obs, action)


def probability(state: DiscState, obs, action):
    """D(s, a) in [0, 1]: how expert-like the pair looks."""
    return jax.nn.sigmoid(logit(state, state.params, obs, action))


def reward(state: DiscState, obs, action):
    """The generator's reward -log(1 - D(s, a)) = softplus(logit)."""
    return jax.nn.softplus(logit(state, state.params, obs, action))


def loss(state: DiscState, params, positives: Tuple[Any, Any], negatives: Tuple[Any, Any], key=None):
    """(total loss, BCE part). ``positives``/``negatives``: (obs, action) batches."""
    total, (bce, _, _) = _loss_and_logits(state, params, positives, negatives, key)
    return total, bce


def _loss_and_logits(state: DiscState, params, positives, negatives, key):
    """(total loss, (BCE part, positives' logits, negatives' logits))."""
    lp = logit(state, params, *positives)
    ln = logit(state, params, *negatives)
    # -log sigmoid(l) = softplus(-l), -log(1 - sigmoid(l)) = softplus(l): stable for any logit.
    bce = jnp.mean(jax.nn.softplus(-lp)) + jnp.mean(jax.nn.softplus(ln))
    if state.config.grad_penalty == 0.0:
        return bce, (bce, lp, ln)
    eps = jax.random.uniform(key, (lp.shape[0], 1))
    mix = jax.tree.map(lambda p, n: eps * p + (1 - eps) * n, positives, negatives)
    grads = jax.vmap(jax.grad(lambda o, a: logit(state, params, o, a), argnums=(0, 1)))(*mix)
    norm = jnp.sqrt(sum(jnp.sum(g**2, axis=-1) for g in grads) + 1e-12)
    return bce + state.config.grad_penalty * jnp.mean((norm - 1.0) ** 2), (bce, lp, ln)


def update(state: DiscState, positives, negatives, key=None):
    """One Adam step on :func:`loss`. Returns (state, info with loss and training accuracy, the
    latter from the logits the loss computed, before the step)."""
    key = jax.random.PRNGKey(0) if key is None else key

    def objective(params):
        return _loss_and_logits(state, params, positives, negatives, key)

    (total, (bce, lp, ln)), grads = jax.value_and_grad(objective, has_aux=True)(state.params)
    updates, opt_state = optax.adam(state.config.lr).update(grads, state.opt_state, state.params)
    new = state.replace(params=optax.apply_updates(state.params, updates), opt_state=opt_state, steps=state.steps + 1)
    acc_pos, acc_neg = _accuracy_of_logits(lp, ln)
    return new, {"disc_loss": total, "disc_bce": bce, "disc_acc_positive": acc_pos, "disc_acc_negative": acc_neg}


def accuracy(state: DiscState, positives, negatives):
    """(share of positives with D > 1/2, share of negatives with D < 1/2)."""
    return _accuracy_of_logits(logit(state, state.params, *positives), logit(state, state.params, *negatives))


def _accuracy_of_logits(lp, ln):
    return jnp.mean((lp > 0).astype(jnp.float32)), jnp.mean((ln < 0).astype(jnp.float32))
