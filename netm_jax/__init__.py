"""netm-jax: expert-guided replay for obstacle-avoiding arm trajectories, in JAX and MuJoCo MJX."""

__version__ = "0.1.0"
