"""The baseline of benchmarks/cpu_vs_sb3.py: Stable-Baselines3's SAC on this project's Gymnasium env, with the
same settings as ours (256x256 networks, batch 64, one update a step after a 1,000-step warm-up, replay
100,000), alone or as several processes side by side (how SB3 runs several seeds)."""

from __future__ import annotations

import multiprocessing
import os
import time

WARMUP = 1000


def sb3_warm(dynamics: str):
    """SB3's model after its warm-up and 200 updating steps, ready to time."""
    _, model = sb3_model(dynamics)
    model.learn(WARMUP + 200)
    return model


def sb3(model, timed_steps: int) -> dict:
    import stable_baselines3
    import torch

    t0 = time.perf_counter()
    model.learn(timed_steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    return {
        "impl": f"stable-baselines3 {stable_baselines3.__version__} "
        f"(torch {torch.__version__}, {torch.get_num_threads()} threads)",
        "seeds": 1,
        "env_steps_timed": timed_steps,
        "seconds": dt,
        "env_steps_per_s": timed_steps / dt,
    }


def _sb3_worker(conn, barrier, dynamics: str, threads: int):
    """One SB3 process of --sb3-procs: warms its model, then times the steps each message asks for,
    starting with the others (the barrier), and sends back its (start, end) on the shared clock."""
    import torch

    torch.set_num_threads(threads)
    model = sb3_warm(dynamics)
    conn.send("ready")
    while (steps := conn.recv()) is not None:
        barrier.wait()
        t0 = time.perf_counter()  # CLOCK_MONOTONIC: one clock for every process of the machine
        model.learn(steps, reset_num_timesteps=False)
        conn.send((t0, time.perf_counter()))


class Sb3Processes:
    """``n`` SB3 trainings side by side, each its own process and model, timed over the same steps."""

    def __init__(self, n: int, dynamics: str):
        ctx = multiprocessing.get_context("spawn")
        self.n, self.threads = n, max(1, (os.cpu_count() or 1) // n)
        barrier = ctx.Barrier(n)
        self.conns, self.procs = [], []
        for _ in range(n):
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_sb3_worker, args=(there, barrier, dynamics, self.threads), daemon=True)
            proc.start()
            self.conns.append(here)
            self.procs.append(proc)
        for c in self.conns:
            if c.recv() != "ready":
                raise RuntimeError("an SB3 process did not start")

    def time(self, steps: int) -> dict:
        import stable_baselines3
        import torch

        for c in self.conns:
            c.send(steps)
        spans = [c.recv() for c in self.conns]
        dt = max(t1 for _, t1 in spans) - min(t0 for t0, _ in spans)
        return {
            "impl": f"stable-baselines3 {stable_baselines3.__version__} (torch {torch.__version__}), "
            f"{self.n} processes side by side, "
            f"{self.threads} thread{'s' if self.threads > 1 else ''} each",
            "seeds": self.n,
            "env_steps_timed": steps * self.n,
            "seconds": dt,
            "env_steps_per_s": steps * self.n / dt,
        }

    def close(self):
        for c in self.conns:
            c.send(None)
        for p in self.procs:
            p.join(timeout=30)


def sb3_model(dynamics: str):
    import importlib

    import gymnasium
    import stable_baselines3

    importlib.import_module("netm_jax.envs.gym")  # registers the ids

    env = gymnasium.make("NetmPanda-static-v0", reward="osr", dynamics=dynamics)
    model = stable_baselines3.SAC(
        "MlpPolicy",
        env,
        policy_kwargs={"net_arch": [256, 256]},
        batch_size=64,
        train_freq=1,
        gradient_steps=1,
        learning_starts=WARMUP,
        buffer_size=100_000,
        learning_rate=1.5e-4,
        gamma=0.99,
        tau=0.001,
        device="cpu",
        seed=0,
        verbose=0,
    )
    return env, model
