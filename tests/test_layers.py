"""The package's architecture, checked from its source: imports run one way (util and the
glossary -> data -> models -> inference -> evaluation | training -> study -> entry points), no
module imports another in a circle (lazy imports inside functions included), nothing private
crosses a module boundary, and every module is a room a reader can hold."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "lib" / "motion_transition"
ROOT_NAME = "motion_transition"

# Lower numbers sit lower. Evaluation and training share a rank: neither may import the other.
LAYERS = {"conventions": 0, "util": 0, "data": 1, "models": 2, "inference": 3, "evaluation": 4, "training": 4,
          "study": 5}
ENTRY_POINTS = {"transition", "fast_inference", "benchmark", "sweeps", "train", "checkpoint_convert"}
MAX_LINES = 600


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(path: Path) -> list[tuple[str, list[str], int]]:
    """(imported module, names taken from it, line) of every import statement, lazy ones too."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names if a.name.split(".")[0] == ROOT_NAME]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != ROOT_NAME:
                continue
            names = [a.name for a in node.names]
            # "from package import module" imports the module
            submodules = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
            found += [(m, [], node.lineno) for m in submodules]
            rest = [n for n in names if f"{target}.{n}" not in MODULES]
            if rest or not submodules:
                found.append((target, rest, node.lineno))
    return found


def layer_of(module: str):
    """(rank, room) of a module: its layer, and the sub-package it lives in."""
    parts = module.split(".")
    if len(parts) == 1:
        return -1, ROOT_NAME  # the package itself: its version only
    head = parts[1]
    if head in ENTRY_POINTS and len(parts) == 2:
        return 6, head
    return LAYERS[head], head


def test_the_layer_table_names_every_room():
    rooms = {m.split(".")[1] for m in MODULES if m.count(".") >= 1}
    assert rooms <= set(LAYERS) | ENTRY_POINTS, sorted(rooms - set(LAYERS) - ENTRY_POINTS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_one_way(module):
    rank, room = layer_of(module)
    for target, _, line in imports_of(MODULES[module]):
        if target == ROOT_NAME:
            continue
        target_rank, target_room = layer_of(target)
        where = f"{MODULES[module].relative_to(PACKAGE.parent)}:{line} imports {target}"
        assert target_rank != 6, f"{where}: entry points are for users, not for the library"
        if target_room == room:
            continue
        assert target_rank < rank, f"{where}: {target_room} (layer {target_rank}) is not below {room} (layer {rank})"


def test_no_module_imports_itself_round_a_circle():
    graph = {m: {t for t, _, _ in imports_of(p) if t in MODULES and t != m} for m, p in MODULES.items()}
    # A package's __init__ is not a dependency of its modules here: importing the package
    # runs it, but none of them reads a name from it.
    for m in graph:
        graph[m] = {t for t in graph[m] if not (MODULES[t].name == "__init__.py" and m.startswith(t + "."))}
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                circle = stack[stack.index(nxt):] + [nxt]
                pytest.fail("import circle: " + " -> ".join(circle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_nothing_private_crosses_a_module_boundary(module):
    for target, names, line in imports_of(MODULES[module]):
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        assert not private, f"{module}:{line} imports private {private} from {target}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_every_module_is_a_room_a_reader_can_hold(module):
    path = MODULES[module]
    text = path.read_text(encoding="utf-8")
    lines = text.count("\n")
    assert lines <= MAX_LINES, f"{path.relative_to(PACKAGE.parent)} has {lines} lines (at most {MAX_LINES})"
    if path.name == "__main__.py" or text.strip():
        assert ast.get_docstring(ast.parse(text)), f"{path.relative_to(PACKAGE.parent)} has no docstring saying what it holds"


def test_the_checker_sees_a_lazy_upward_import(tmp_path, monkeypatch):
    """The walk itself: a data module that imported training would be caught."""
    fake = PACKAGE / "data" / "features.py"
    source = fake.read_text(encoding="utf-8") + "\n\ndef _late():\n    from motion_transition.training import trainer\n"
    copy = tmp_path / "motion_transition" / "data" / "features.py"
    copy.parent.mkdir(parents=True)
    copy.write_text(source, encoding="utf-8")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path / "motion_transition")
    found = [t for t, _, _ in imports_of(copy)]
    assert "motion_transition.training.trainer" in found
    assert layer_of("motion_transition.training.trainer")[0] > layer_of("motion_transition.data.features")[0]


def test_the_public_paths_of_the_readme_still_work():
    from motion_transition import fast_inference, inference, transition
    from motion_transition.inference.fast import FastGenerator
    from motion_transition.inference.transition import TransitionGenerator

    assert transition.TransitionGenerator is TransitionGenerator is inference.TransitionGenerator
    assert fast_inference.FastGenerator is FastGenerator is inference.FastGenerator


@pytest.mark.parametrize("entry", ["transition", "benchmark", "sweeps", "study", "train"])
def test_the_command_lines_of_the_readme_still_start(entry):
    import subprocess

    done = subprocess.run([sys.executable, "-m", f"motion_transition.{entry}", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout
