"""The study's command-line parameters (``-p key=value``): parsed, and checked against the
notebooks that take them before any notebook runs (:func:`override_problems`)."""

import json

from motion_transition.study.notebooks import parameter_defaults, parameter_mismatch
from motion_transition.study.profiles import parameter_out_of_range


def parse_override(text):
    """``"key=value"`` to ``(key, value)``; the value is JSON when it parses, else a string.

    So ``seed=3`` gives an int, ``flag=true`` a bool, ``x=null`` None, ``name=walk`` a string.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise ValueError(f"expected key=value with a Python identifier as key, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key, value


# --------------------------------------------------------------------------- parameters


class ParameterError(ValueError):
    """Parameters that the notebooks cannot take; ``problems`` holds one line for each."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


def _declared_defaults(py_path):
    """The defaults of a notebook's parameters cell; empty when it has none (it takes none)."""
    try:
        return parameter_defaults(py_path)
    except ValueError:
        return {}


def override_problems(notebooks, overrides):
    """One line for each command-line parameter that a notebook of ``notebooks`` declares with a
    default of another type (``seed = "abc"`` where the cell says ``seed = 0``), or whose value
    is out of the range of :func:`motion_transition.study.profiles.parameter_out_of_range`.
    Empty when every notebook can take them; one that no notebook declares is ignored (the run
    warns about it)."""
    defaults = {path.stem: _declared_defaults(path) for path in notebooks}
    problems = []
    for key, value in overrides.items():
        shown = f"parameter {key} = {json.dumps(value)}"
        declaring = {name: declared[key] for name, declared in defaults.items() if key in declared}
        expected = {}  # what the value should have been -> the notebooks that say so
        for name, default in declaring.items():
            if (what := parameter_mismatch(value, default)) is not None:
                expected.setdefault(what, []).append(name)
        for what, names in expected.items():
            problems.append(f"{shown}: expected {what}, the type of its default in {', '.join(names)}")
        if declaring and not expected and (what := parameter_out_of_range(key, value)) is not None:
            problems.append(f"{shown}: expected {what}")
    return problems
