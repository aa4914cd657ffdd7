"""The study's notebooks as files: finding and selecting them, converting a jupytext percent
script to a notebook, reading the parameters its ``parameters`` cell declares, checking the
kernel, and keeping each ``NN_name.py`` paired with its output-free ``NN_name.ipynb``."""

import ast
import dataclasses
import math
import os
import sys
from pathlib import Path

import jupytext
import nbformat
import papermill

from motion_transition.util import atomic, repository

# Study notebooks are numbered; other .py files in notebooks/ (helpers) are not run.


NOTEBOOK_GLOB = "[0-9][0-9]_*.py"

# jupyter_client replaces a bare "python" in this kernel's argv by sys.executable, so the
# kernel runs in the interpreter that runs the study (checked by check_kernel).
KERNEL_NAME = "python3"
KERNELSPEC = {"name": KERNEL_NAME, "display_name": "Python 3 (ipykernel)", "language": "python"}
# The kernel application's own warnings (transport encryption, say) would break the progress
# lines; the notebook's warnings still reach its cells' outputs.
KERNEL_ARGUMENTS = ["--IPKernelApp.log_level=ERROR"]

# Cells papermill adds to an executed notebook; they are not cells of the source.
INJECTED_TAG = "injected-parameters"
ERROR_MARKER_TAG = "papermill-error-cell-tag"


REPO_ROOT = repository.ROOT


# --------------------------------------------------------------------------- notebooks


def discover_notebooks(notebooks_dir):
    """The study notebooks (``NN_name.py``) in ``notebooks_dir``, in name order."""
    return sorted(Path(notebooks_dir).glob(NOTEBOOK_GLOB))


def select_notebooks(available, names):
    """The notebooks of ``available`` named in ``names``, in name order.

    A name is a stem (``01_manifold``) or its number (``01``). ``names`` None means all; an
    empty selection is refused (a ValueError), never taken for all.
    """
    if names is None:
        return list(available)
    if not names:
        raise ValueError("the notebook selection is empty; name at least one notebook (a stem or its number)")
    by_stem = {path.stem: path for path in available}
    chosen = set()
    for name in names:
        matches = [p for stem, p in by_stem.items() if stem == name or stem.split("_", 1)[0] == name]
        if not matches:
            known = ", ".join(by_stem) or "none"
            raise ValueError(f"no notebook called {name!r}; available: {known}")
        chosen.update(matches)
    return sorted(chosen)


def source_notebook(py_path):
    """The notebook that a percent script stands for, with no outputs.

    Cell ids follow the cell's position so that regenerating an unchanged notebook gives the
    same file (jupytext would draw random ids, a diff on every sync).
    """
    nb = jupytext.read(py_path)
    # The filters jupytext inferred stay, so that saving the .ipynb from Jupyter rewrites the
    # .py as it is; the text representation describes the .py, not the notebook.
    nb.metadata.get("jupytext", {}).pop("text_representation", None)
    nb.metadata["kernelspec"] = dict(KERNELSPEC)
    nb.metadata["language_info"] = {"name": "python"}
    for index, cell in enumerate(nb.cells):
        cell["id"] = f"cell-{index}"
    return nb


def convert_notebook(py_path, build_dir):
    """Write the notebook of ``py_path`` to ``build_dir/notebooks/`` and return its path."""
    target = Path(build_dir) / "notebooks" / f"{Path(py_path).stem}.ipynb"
    atomic.write_text(target, nbformat.writes(source_notebook(py_path)))
    return target


def declared_parameters(notebook_path):
    """The names declared by the cell tagged ``parameters`` (empty if there is none)."""
    return set(papermill.inspect_notebook(str(notebook_path)))


def split_parameters(parameters, declared):
    """``(passed, ignored)``: the parameters the notebook declares, and the names of the rest."""
    passed = {key: value for key, value in parameters.items() if key in declared}
    ignored = sorted(key for key in parameters if key not in declared)
    return passed, ignored


def check_kernel(kernel_name=KERNEL_NAME):
    """Fail unless ``kernel_name`` starts the interpreter running this process.

    A kernelspec that names another interpreter by absolute path (a user-level one shadowing
    the virtual environment's, say) would run the study against other packages, silently.
    """
    from jupyter_client.kernelspec import KernelSpecManager

    executable = KernelSpecManager().get_kernel_spec(kernel_name).argv[0]
    major, minor = sys.version_info[:2]
    if executable in {"python", f"python{major}", f"python{major}.{minor}"}:
        return  # jupyter_client substitutes sys.executable
    ours = Path(os.path.abspath(sys.executable))
    theirs = Path(os.path.abspath(executable))
    if theirs.parent != ours.parent:
        raise RuntimeError(
            f"kernel {kernel_name!r} runs {executable}, not this interpreter ({sys.executable}); "
            f"reinstall it with: {sys.executable} -m ipykernel install --sys-prefix"
        )


# --------------------------------------------------------------------------- pairing


def _inputs(nb):
    """What pairing compares: each cell's type, source and tags (other metadata is editor state)."""
    return [
        (cell.cell_type, cell.source, tuple(cell.get("metadata", {}).get("tags", [])))
        for cell in nb.cells
    ]


def _has_outputs(nb):
    """Whether any code cell of ``nb`` has outputs or an execution count."""
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    return any(cell.get("outputs") or cell.get("execution_count") is not None for cell in code)


def check_pairing(notebooks_dir=None):
    """Problems with the ``.py``/``.ipynb`` pairs in ``notebooks_dir``, one string each.

    A pair is fine when the ``.ipynb`` exists, has the cells (type, source, tags) of the
    ``.py`` and carries no outputs nor execution counts. An empty list means all is well.
    """
    notebooks_dir = Path(notebooks_dir or repository.ROOT / "notebooks")
    problems = []
    for py_path in discover_notebooks(notebooks_dir):
        ipynb = py_path.with_suffix(".ipynb")
        if not ipynb.is_file():
            problems.append(f"{ipynb.name}: missing (run python -m motion_transition.study --sync)")
            continue
        paired = nbformat.read(ipynb, as_version=4)
        if _inputs(paired) != _inputs(source_notebook(py_path)):
            problems.append(f"{ipynb.name}: out of date with {py_path.name} (run --sync)")
        if _has_outputs(paired):
            problems.append(f"{ipynb.name}: carries outputs (run --sync)")
    for ipynb in sorted(notebooks_dir.glob(NOTEBOOK_GLOB.replace(".py", ".ipynb"))):
        if not ipynb.with_suffix(".py").is_file():
            problems.append(f"{ipynb.name}: has no {ipynb.stem}.py, the source of truth")
    return problems


def sync_notebooks(notebooks_dir=None):
    """Regenerate each ``.ipynb`` from its ``.py``, without outputs; return those rewritten.

    Pairs already in step are left untouched, so that a sync is a no-op in git.
    """
    notebooks_dir = Path(notebooks_dir or repository.ROOT / "notebooks")
    written = []
    for py_path in discover_notebooks(notebooks_dir):
        ipynb = py_path.with_suffix(".ipynb")
        if ipynb.is_file():
            paired = nbformat.read(ipynb, as_version=4)
            source = source_notebook(py_path)
            if _inputs(paired) == _inputs(source) and not _has_outputs(paired):
                continue
        atomic.write_text(ipynb, jupytext.writes(source_notebook(py_path), fmt="ipynb"))
        written.append(ipynb)
    return written


def parameter_defaults(py_path) -> dict:
    """The parameters the ``parameters`` cell of a percent-format notebook declares, with their
    default values (literals only; others map to None)."""
    path = Path(py_path)
    cells = [c for c in jupytext.read(path).cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    if not cells:
        raise ValueError(f"{path} has no cell tagged 'parameters'")
    defaults = {}
    for node in ast.parse(cells[0].source).body:
        if isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    try:
                        defaults[target.id] = ast.literal_eval(node.value)
                    except ValueError:
                        defaults[target.id] = None
    return defaults


def config_disagreements(defaults: dict, configs, exempt=()) -> list[str]:
    """The parameters of ``defaults`` that name a field of one of the dataclasses ``configs``
    but default to another value (lists compare as tuples), less the ``exempt`` names; one
    line each. Empty when the notebook types no default of its own."""
    found = []
    for config in configs:
        for field in dataclasses.fields(config):
            if field.name not in defaults or field.name in exempt:
                continue
            expected = field.default if field.default is not dataclasses.MISSING else field.default_factory()
            value = defaults[field.name]
            value = tuple(value) if isinstance(value, list) else value
            if value != expected:
                found.append(f"{field.name} = {value!r}, but {config.__name__}.{field.name} = {expected!r}")
    return found


# --------------------------------------------------------------------------- parameter types

_VALUE_KINDS = {bool: ("true or false", "true/false values"), int: ("an integer", "integers"),
                float: ("a finite number", "numbers"), str: ("a string", "strings"), list: ("a list", "lists"),
                dict: ("an object ({...})", "objects")}


def _fits(value, default) -> bool:
    """Whether ``value`` is of the type of ``default``; an integer will do for a float, a bool
    never does for a number (JSON's ``true`` is not a count)."""
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        return isinstance(value, type(default))
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return isinstance(value, int) or (isinstance(default, float) and math.isfinite(value))


def parameter_mismatch(value, default) -> str | None:
    """What a value given for a parameter whose ``parameters``-cell default is ``default`` should
    have been (``"an integer"``), or None when it fits. A default of None (or one that is not a
    literal, see :func:`parameter_defaults`) takes any value. A non-empty list default whose
    items share a type asks the same of the value's items."""
    if default is None:
        return None
    singular, _ = _VALUE_KINDS.get(type(default), (f"a {type(default).__name__}", ""))
    if not _fits(value, default):
        return singular + (" (quote digits to make them one: '\"12\"')" if isinstance(default, str) else "")
    if isinstance(default, list) and default and len({type(item) for item in default}) == 1:
        if any(not _fits(item, default[0]) for item in value):
            return f"a list of {_VALUE_KINDS.get(type(default[0]), ('', 'values'))[1]}"
    return None
