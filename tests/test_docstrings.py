"""Every public name of ``flexpin.__all__`` is documented the numpydoc way: a summary line, and
``Parameters`` / ``Returns`` sections where it takes or returns anything."""

from __future__ import annotations

import ast
import importlib
import inspect
import re
import textwrap
from pathlib import Path

import pytest

import flexpin


def _section(doc: str, name: str) -> bool:
    return re.search(rf"^\s*{name}\s*\n\s*-{{3,}}\s*$", doc, re.M) is not None


def _takes_parameters(fn) -> bool:
    sig = inspect.signature(fn)
    return any(p.name not in ("self", "cls") for p in sig.parameters.values())


def _returns_value(fn) -> bool:
    """A ``return <value>`` in the function's own body (not in nested functions), or a return
    annotation other than None."""
    ann = inspect.signature(fn).return_annotation
    if ann not in (inspect.Signature.empty, None, "None"):
        return True
    try:
        src = textwrap.dedent(inspect.getsource(fn))
    except (OSError, TypeError):
        return False
    tree = ast.parse(src).body[0]

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue
            if isinstance(child, ast.Return) and child.value is not None:
                return True
            if walk(child):
                return True
        return False

    return walk(tree)


def _public():
    for name in flexpin.__all__:
        obj = getattr(flexpin, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield name, obj


@pytest.mark.parametrize("name,obj", list(_public()), ids=[n for n, _ in _public()])
def test_public_name_has_a_numpydoc_docstring(name, obj):
    doc = inspect.getdoc(obj) or ""
    assert doc.strip(), f"flexpin.{name} has no docstring"
    assert doc.strip().splitlines()[0].strip(), f"flexpin.{name}: the docstring starts with an empty line"
    if inspect.isfunction(obj):
        if _takes_parameters(obj):
            assert _section(doc, "Parameters"), f"flexpin.{name} takes parameters but documents none"
        if _returns_value(obj):
            assert _section(doc, "Returns"), f"flexpin.{name} returns a value but has no Returns section"
        return
    # a class: its constructor's parameters (or, for a dataclass, its fields) are documented
    init = obj.__dict__.get("__init__")
    if getattr(obj, "__dataclass_fields__", None):
        assert _section(doc, "Attributes") or _section(doc, "Parameters"), (
            f"flexpin.{name} (a dataclass) documents neither its Attributes nor its Parameters"
        )
    elif init is not None and inspect.isfunction(init) and _takes_parameters(init):
        init_doc = inspect.getdoc(init) or ""
        assert _section(doc, "Parameters") or _section(init_doc, "Parameters"), (
            f"flexpin.{name}(...) takes parameters but documents none"
        )


def test_the_check_sees_missing_sections():
    """The check itself: a function with parameters and a value but no sections fails it."""

    def f(x):
        """Double x."""
        return 2 * x

    assert _takes_parameters(f) and _returns_value(f)
    assert not _section(inspect.getdoc(f), "Parameters")


# ---- cross-references: every ``flexpin.a.b`` named in a docstring or comment exists, so a reader
# following one after the package was reorganised is not sent to a module that is gone
PACKAGE = Path(__file__).resolve().parent.parent / "flexpin"
REFERENCE = re.compile(r"`~?(flexpin(?:\.[A-Za-z_][A-Za-z0-9_]*)+)`")


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):  # the longest importable prefix, then attributes
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for p in parts[i:]:
            if not hasattr(obj, p):
                return False
            obj = getattr(obj, p)
        return True
    return False


def test_cross_references_resolve():
    refs = {}
    for f in sorted(PACKAGE.rglob("*.py")):
        for m in REFERENCE.finditer(f.read_text(encoding="utf-8")):
            refs.setdefault(m.group(1), set()).add(str(f.relative_to(PACKAGE.parent)))
    assert len(refs) > 50  # (the pattern still finds the references)
    broken = {name: sorted(files) for name, files in refs.items() if not _resolves(name)}
    assert not broken, f"docstring references to objects that do not exist: {broken}"
