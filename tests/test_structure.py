"""The repository's shape: no import circle in the package, small modules and functions, a short README,
and text that speaks in the present tense (no work-log or tracker numbers, no files outside the repository)."""

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "netm_jax"
CODE = [p for d in ("netm_jax", "experiments", "benchmarks", "tests", "mjcf") for p in (ROOT / d).rglob("*.py")]


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict:
    """Module -> the package's modules it imports anywhere in its file (function-local imports included)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}

    def resolve(name: str):
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps |= {resolve(a.name) for a in node.names if a.name.startswith("netm_jax")}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("netm_jax") and not node.level:
                deps |= {resolve(f"{node.module}.{a.name}") or resolve(node.module) for a in node.names}
        graph[name] = deps - {name, None}
    return graph


def cycles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_the_package():
    graph = import_graph()
    assert "netm_jax.host_loop" in graph and "netm_jax.run_folder" in graph["netm_jax.host_loop"]
    assert cycles(graph) == []


def test_modules_and_functions_are_small():
    too_long = []
    for path in CODE:
        text = path.read_text()
        if text.count("\n") > 400:
            too_long.append(f"{path.relative_to(ROOT)}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 100:
                too_long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
    assert too_long == []


def test_the_readme_reads_in_five_minutes():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) < 130 and max(len(line) for line in lines) < 120


def test_the_text_speaks_in_the_present_tense():
    pattern = re.compile(r"ses" r"sion ?[0-9]|iss" r"ue ?#?[0-9]|\.\./sha" r"red|DES" r"IGN\.md", re.IGNORECASE)
    suffixes = {".py", ".md", ".ipynb", ".toml", ".cfg", ".txt", ".sh", ".xml", ""}
    skip = {".git", ".jax_cache", "runs", "__pycache__", ".whl", ".gpu", ".pytest_cache", "build", "dist"}
    found = []
    for path in ROOT.rglob("*"):
        parts = path.relative_to(ROOT).parts
        if (
            path.is_file()
            and path.suffix in suffixes
            and not skip & set(parts)
            and not any(".egg-info" in p for p in parts)
        ):
            for i, line in enumerate(path.read_text(errors="ignore").splitlines(), 1):
                if pattern.search(line):
                    found.append(f"{path.relative_to(ROOT)}:{i}")
    assert found == []


# Import name -> distribution, for the third-party modules whose names differ from their packages'.
DISTRIBUTIONS = {"yaml": "PyYAML", "orbax": "orbax-checkpoint", "PIL": "pillow"}


def test_every_module_the_package_imports_is_a_declared_dependency():
    import sys
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    # The extras the package imports where a command asks for them: video (MP4, else a GIF), wandb (--wandb).
    extras = project["optional-dependencies"]
    declared = {
        re.split(r"[<>=!\[ ]", d, maxsplit=1)[0].lower()
        for d in project["dependencies"] + extras["video"] + extras["wandb"]
    }
    imported = set()
    for path in (ROOT / "netm_jax").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported.add(node.module.split(".")[0])
    third_party = imported - set(sys.stdlib_module_names) - {"netm_jax", "__future__"}
    missing = sorted(m for m in third_party if DISTRIBUTIONS.get(m, m).lower() not in declared)
    assert missing == [], f"imported but not in pyproject.toml's dependencies: {missing}"


def test_the_command_line_and_its_configs_read_without_jax():
    """`netm-jax --help`, every command's parser and the config dataclasses import no JAX, MuJoCo or NumPy,
    so that help answers at once; policy files read with NumPy alone."""
    import subprocess
    import sys

    code = (
        "import sys; from netm_jax.cli import build_parser; build_parser(); "
        "from netm_jax import config_io, train_config; train_config.TrainConfig(); "
        "heavy = [m for m in ('jax', 'jaxlib', 'mujoco', 'flax', 'optax', 'brax', 'numpy') if m in sys.modules]; "
        "import netm_jax.policy; "
        "heavy += [m for m in ('jax', 'mujoco') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
