"""benchmarks/kernel_census.py: kernels weighted by loop trip counts and attributed to named scopes."""

import pathlib
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import kernel_census  # noqa: E402


def test_a_scanned_scope_counts_once_per_iteration():
    def body(x, _):
        with jax.named_scope("ik"):
            y = jnp.sort(x)  # a sort: its own kernel, never fused away
        with jax.named_scope("agent_update"):
            z = jnp.sort(-y)
        return z, None

    hlo = jax.jit(lambda x: jax.lax.scan(body, x, None, length=7)[0]).lower(jnp.arange(5.0)).compile().as_text()
    c = kernel_census.census(hlo)
    assert c["loop_iterations"] and sum(c["loop_iterations"].values()) == 7
    assert c["loops_without_trip_count"] == []
    assert c["kernels"]["ik"] >= 7 and c["kernels"]["ik"] % 7 == 0
    assert c["kernels"]["agent_update"] >= 7 and c["kernels"]["agent_update"] % 7 == 0


def test_bare_strips_transformations():
    assert kernel_census._bare("vmap(jit(ik))") == "ik" and kernel_census._bare("ik") == "ik"


def test_each_branch_of_a_conditional_counts_once():
    hlo = "\n".join([
        "ENTRY %main (p: f32[]) -> f32[] {",
        "  %p = f32[] parameter(0)",
        "  %i = s32[] parameter(1)",
        '  ROOT %c = f32[] conditional(%i, %p, %p), branch_computations={%b0, %b1}, metadata={op_name="ik"}',
        "}",
        "%b0 (x: f32[]) -> f32[] {",
        "  %x = f32[] parameter(0)",
        '  ROOT %s = f32[] sine(%x), metadata={op_name="ik"}',
        "}",
        "%b1 (y: f32[]) -> f32[] {",
        "  %y = f32[] parameter(0)",
        '  ROOT %t = f32[] cosine(%y), metadata={op_name="ik"}',
        "}",
    ])  # fmt: skip
    assert kernel_census.census(hlo)["kernels"] == {"ik": 2.0}


def test_replay_sized_copies_are_counted():
    cap = kernel_census.CAPACITY
    hlo = "\n".join([
        f"  %copy.1 = f32[1,{cap},30]{{2,1,0}} copy(%p)",  # a plain copy of a buffer field
        f"  %copy_fusion.2 = f32[1,{cap}]{{1,0}} fusion(%q), kind=kLoop, calls=%fused_copy",  # a GPU copy fusion
        f"  %gather.3 = f32[64,30]{{1,0}} gather(%b, %i)",  # reads of the buffer are not copies
        f"  %copy.4 = f32[{cap + 1}]{{0}} copy(%r)",  # another size
        f"  %dus.5 = f32[1,{cap}]{{1,0}} fusion(%b, %x), kind=kLoop, calls=%fused_dynamic_update_slice",
    ])  # fmt: skip
    assert kernel_census.capacity_copies(hlo) == 2


def test_fusion_breakdown_counts_one_part_by_fusion_kind_and_name():
    import fusion_breakdown

    hlo = "\n".join([
        "ENTRY %main (p: f32[4]) -> f32[4] {",
        "  %p = f32[4] parameter(0)",
        '  %loop_pad_fusion.3 = f32[4] fusion(%p), kind=kLoop, calls=%f1, metadata={op_name="jit(step)/ik/pad"}',
        '  %loop_pad_fusion.12 = f32[4] fusion(%p), kind=kLoop, calls=%f2, metadata={op_name="jit(step)/vmap(ik)/pad"}',
        '  %input_scatter_fusion = f32[4] fusion(%p), kind=kInput, calls=%f3, metadata={op_name="jit(step)/ik/scatter"}',
        '  ROOT %loop_add_fusion.1 = f32[4] fusion(%p), kind=kLoop, calls=%f4, metadata={op_name="jit(step)/frames/add"}',
        "}",
    ])  # fmt: skip
    per = fusion_breakdown.EPISODE_LENGTH
    assert fusion_breakdown.breakdown(hlo, "ik") == {"kLoop loop_pad_fusion": 2 / per, "kInput input_scatter_fusion": 1 / per}
    assert fusion_breakdown.breakdown(hlo, "frames") == {"kLoop loop_add_fusion": 1 / per}
