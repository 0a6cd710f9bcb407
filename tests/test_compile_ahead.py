"""A program compiled in a background thread (netm_jax.compile_ahead) is the jitted function's own:
same results, no second trace where the static arguments match, errors raised in the caller."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax.compile_ahead import CompileAhead, abstract, calling_compiled, mismatch


def _counting_program():
    traces = []

    @functools.partial(jax.jit, static_argnums=1, donate_argnums=0)
    def run(state, k):
        traces.append(k)  # runs once per trace
        return {"x": state["x"] * k + 1.0, "n": state["n"] + k}

    return run, traces


def _state():
    return {"x": jnp.arange(4.0), "n": jnp.int32(0)}


def test_the_compiled_ahead_program_gives_the_jitted_result_without_a_second_trace():
    run, traces = _counting_program()
    ahead = CompileAhead(run, _state(), 3)
    call = calling_compiled(run, ahead)
    out = call(_state(), 3)
    assert traces == [3]  # the background lowering's trace only
    ref, _ = _counting_program()
    expect = ref(_state(), 3)
    np.testing.assert_array_equal(out["x"], expect["x"])
    assert int(out["n"]) == 3
    out = call(out, 3)  # its output feeds it again (the training loop's use), still no new trace
    assert traces == [3] and int(out["n"]) == 6
    call(_state(), 2)  # other static arguments: the jitted function, compiled as usual
    assert traces == [3, 2]
    other = {"x": jnp.arange(5.0), "n": jnp.int32(0)}  # another shape: the compiled program would refuse it
    assert float(call(other, 3)["x"][-1]) == 13.0 and traces == [3, 2, 3]


def test_a_compile_error_is_raised_in_the_caller():
    @functools.partial(jax.jit, static_argnums=1)
    def bad(state, k):
        raise ValueError(f"no program for k={k}")

    ahead = CompileAhead(bad, _state(), 5)
    with pytest.raises(ValueError, match="no program for k=5"):
        calling_compiled(bad, ahead)(_state(), 5)


def test_abstract_keeps_shape_dtype_and_weak_type_not_the_buffer():
    x = jnp.ones((2, 3), jnp.float16)
    w = jnp.asarray(1.0) * 2  # a weakly typed scalar
    a = abstract({"x": x, "w": w, "np": np.zeros(4, np.int32)})
    assert (a["x"].shape, a["x"].dtype) == ((2, 3), jnp.float16)
    assert w.weak_type and a["w"].weak_type and not a["x"].weak_type
    assert (a["np"].shape, a["np"].dtype) == ((4,), np.int32)
    x.delete()  # a donating call may delete the buffer meanwhile: the abstract value does not hold it
    assert a["x"].shape == (2, 3)


def test_the_log_says_whether_the_compiled_program_was_used_and_which_leaf_kept_it_out():
    run, _ = _counting_program()
    lines = []
    call = calling_compiled(run, CompileAhead(run, _state(), 3), log=lines.append)
    out = call(_state(), 3)
    call(out, 3)  # one line only, at the first call
    assert len(lines) == 1 and lines[0].startswith("compile-ahead: used (lower_s ")
    assert "compile_s" in lines[0] and "waited_s" in lines[0]

    lines.clear()
    call = calling_compiled(run, CompileAhead(run, _state(), 3), log=lines.append)
    call({"x": jnp.arange(4.0), "n": jnp.float32(0)}, 3)  # n's dtype differs: the jitted function
    assert len(lines) == 1 and "NOT used" in lines[0] and "['n']" in lines[0] and "float32" in lines[0]
    assert mismatch(_state(), abstract(_state())) is None

    lines.clear()
    call = calling_compiled(run, CompileAhead(run, _state(), 3), log=lines.append)
    call(_state(), 2)  # other static arguments (a shorter last block): no line, no fallback
    call(_state(), 3)
    call({"x": jnp.arange(4.0), "n": jnp.float32(0)}, 3)  # a later call that falls back says so, once
    call({"x": jnp.arange(4.0), "n": jnp.float32(0)}, 3)
    assert len(lines) == 2 and lines[0].startswith("compile-ahead: used")
    assert lines[1].startswith("compile-ahead: a later call does not use it") and "['n']" in lines[1]


def test_the_ab_benchmark_names_the_runs_it_knows_and_renders_a_cut_calls_legs(tmp_path, capsys):
    import json
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
    import compile_ahead_ab

    with pytest.raises(SystemExit) as e:
        compile_ahead_ab.main(["--only", "sac-nope"])
    assert e.value.code == 2 and "--only sac-nope: not a Table 2 run" in capsys.readouterr().err
    row = {"leg": "sequential", "xla_flags": "", "wall_to_first_chunk_s": 197.2, "prefill_s": 50.8, "compile_ahead": None}
    path = tmp_path / "ab.json"
    path.write_text(json.dumps({"meta": {"device": "cpu", "preset": "paper", "runs": ["sac-uniform-osr-both"]}, "rows": [row]}))
    compile_ahead_ab.main(["--render", str(path)])
    assert "| sequential | - | 197.2 | 50.8 | - |" in capsys.readouterr().out
