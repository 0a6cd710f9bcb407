"""benchmarks/program_size.py counts a lowered program's operations by name."""

import pathlib
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import program_size  # noqa: E402


def test_operations_are_counted_by_name():
    def f(a, b):
        def body(i, x):
            return x @ b + 1.0

        return jax.lax.fori_loop(0, 3, body, a @ b)

    text = jax.jit(f).lower(jnp.ones((2, 2)), jnp.ones((2, 2))).as_text()
    ops = program_size.count_ops(text)
    assert ops["dot_general"] == 2 and ops["while"] == 1, ops  # one product outside the loop, one inside it
    assert ops["add"] >= 2  # the loop's counter and the body's + 1.0
    hand = '%0 = stablehlo.add %a, %b : tensor<f32>\n  %1:2 = stablehlo.while(%i = %0) : tensor<f32>\n  stablehlo.return %0 : tensor<f32>\n'
    assert program_size.count_ops(hand) == {"add": 1, "while": 1, "return": 1}
