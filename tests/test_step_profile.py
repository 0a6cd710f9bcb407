"""benchmarks/step_profile.py: reading a profiler trace's device events back (no compile: hand-made traces)."""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import step_profile


def _x(pid, tid, ts, dur, name, **args):
    return {"ph": "X", "pid": pid, "tid": tid, "ts": ts, "dur": dur, "name": name, "args": args}


def _meta(pid, name, tid=None):
    if tid is None:
        return {"ph": "M", "pid": pid, "name": "process_name", "args": {"name": name}}
    return {"ph": "M", "pid": pid, "tid": tid, "name": "thread_name", "args": {"name": name}}


def test_busy_is_the_union_of_overlapping_and_disjoint_intervals():
    events = [
        {"ts": 0, "dur": 10},
        {"ts": 5, "dur": 10},
        {"ts": 20, "dur": 5},
        {"ts": 21, "dur": 1},
        {"ts": 30, "dur": 0},
    ]
    # [0, 15) and [20, 25): 15 + 5, the nested [21, 22) and the empty one add nothing
    assert step_profile.busy_us(events) == 20


def test_gpu_events_come_from_the_stream_lines_only():
    trace = {
        "traceEvents": [
            _meta(1, "/host:CPU"),
            _meta(2, "/device:GPU:0 (pid 2)"),
            _meta(2, "Stream #14(Compute)", tid=14),
            _meta(2, "XLA Ops", tid=99),
            _x(1, 7, 0, 50, "PjitFunction(run)"),
            _x(2, 14, 0, 3, "loop_fusion", hlo_op="loop_fusion.1"),
            _x(2, 99, 0, 3, "loop_fusion.1"),  # the derived line: the same kernel again
            _x(2, 14, 4, 2, "ik_kernel", hlo_op="custom-call.3"),
        ]
    }
    events, source = step_profile.device_events(trace)
    assert source == "gpu streams"
    assert [step_profile.op_name(e) for e in events] == ["loop_fusion.1", "custom-call.3"]


def test_cpu_events_are_those_that_name_an_hlo_op():
    trace = {
        "traceEvents": [
            _meta(1, "/host:CPU"),
            _x(1, 7, 0, 50, "PjitFunction(run)"),
            _x(1, 8, 1, 2, "add.1", hlo_op="add.1"),
        ]
    }
    events, source = step_profile.device_events(trace)
    assert source == "hlo ops" and [e["name"] for e in events] == ["add.1"]


HLO = """HloModule jit_run

%body (p: f32[4]) -> f32[4] {
  %p = f32[4] parameter(0)
  ROOT %fusion.2 = f32[4] fusion(f32[4] %p), kind=kLoop, calls=%fused, metadata={op_name="jit(run)/vmap(ik)/add"}
}

ENTRY %main (a: f32[4]) -> f32[4] {
  %a = f32[4] parameter(0)
  %while.1 = f32[4] while(f32[4] %a), condition=%cond, body=%body
  ROOT %sort.3 = f32[4] sort(f32[4] %while.1), metadata={op_name="jit(run)/distances/sort"}
}
"""


def test_a_command_buffers_kernels_are_named_by_the_kernel_not_the_buffer():
    in_graph = _x(2, 14, 0, 1, "loop_add_fusion_4", hlo_op="command_buffer_16")
    assert step_profile.op_name(in_graph) == "loop_add_fusion_4"
    assert step_profile.parts_of_ops(HLO)["fusion_2"] == "ik"  # the kernel's name for %fusion.2


def test_a_triton_calls_kernel_name_maps_to_its_part():
    for config in ('backend_config={name = "netm_ik", ir = "..."}', 'backend_config="{\\"name\\":\\"netm_ik\\"}"'):
        line = (
            f'  %custom-call.3 = f32[64] custom-call(f32[64] %p), custom_call_target="__gpu$xla.gpu.triton", {config}, '
            'metadata={op_name="jit(run)/vmap(ik)/pallas_call"}'
        )
        parts = step_profile.parts_of_ops(
            HLO.replace("  %p = f32[4] parameter(0)\n", "  %p = f32[4] parameter(0)\n" + line + "\n", 1)
        )
        assert parts["custom-call.3"] == "ik" and parts["netm_ik"] == "ik", config


def test_parts_come_from_the_hlo_and_loops_are_left_out():
    parts = step_profile.parts_of_ops(HLO)
    assert parts["fusion.2"] == "ik" and parts["sort.3"] == "distances" and parts["while.1"] is None
    events = [
        {"ts": 0, "dur": 100, "name": "while.1", "args": {"hlo_op": "while.1"}},  # holds the others on CPU
        {"ts": 1, "dur": 4, "name": "f", "args": {"hlo_op": "fusion.2"}},
        {"ts": 6, "dur": 2, "name": "f", "args": {"hlo_op": "fusion.2"}},
        {"ts": 9, "dur": 1, "name": "s", "args": {"hlo_op": "sort.3"}},
        {"ts": 10, "dur": 1, "name": "mystery", "args": {}},
    ]
    s = step_profile.summarise(events, steps=2, parts=parts)
    assert s["kernels_per_step"] == 2.0  # four kernels over two steps; the loop is not one
    assert s["traced_us_per_step"] == 5.0 and s["busy_us_per_step"] == 4.0 and s["idle_us_per_step"] == 1.0
    assert s["us_per_step_by_part"] == {"ik": 3.0, "distances": 0.5, "unmatched": 0.5}
    top = s["top_kernels"][0]
    assert top["op"] == "fusion.2" and top["launches_per_step"] == 1.0 and top["mean_us"] == 3.0
