"""The progress line a run prints after each chunk: the time in, the time left, the pace."""


def test_progress_lines_name_the_time_in_and_left():
    import io

    import numpy as np

    from netm_jax import progress

    assert [progress.clock(s) for s in (4.4, 65, 3725)] == ["4s", "1m05s", "1h02m"]
    out = io.StringIO()
    bar = progress.Progress(100, stream=out, done=20, env_steps=2000)  # a run resumed at episode 20
    metrics = {"accuracy": np.full((2, 1), 0.5), "safe_rate": np.ones((2, 1)), "reward": np.zeros((2, 1))}
    for done in (30, 40, 100):
        bar.last_t -= 10.0  # each chunk of 10 episodes took 10 s
        bar.update(done, done * 100, metrics)
    lines = out.getvalue().splitlines()
    assert " in |" in lines[0] and "left" not in lines[0]  # the first chunk compiles: no estimate
    assert ", 1m00s left | 100 steps/s | acc 50.0% | safe 100.0%" in lines[1]
    assert "episode 100/100" in lines[2] and "left" not in lines[2]
