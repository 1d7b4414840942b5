"""The public API's docstrings are numpydoc and tell a newcomer how to call each object.

The public API: every class and function named in the ``__all__`` of a public ``rtdsst`` module
and defined in rtdsst, checked once even when several modules re-export it. numpydoc's own
validator (``numpydoc.validate``) does the checking, for the codes below:

- GL08  no docstring: nothing to read.
- SS01  no one-line summary: nothing to find the object by in a listing.
- PR01  a parameter of the signature is not documented: the caller guesses what to pass.
- PR02  a documented parameter is not in the signature: the docstring is out of date.
- PR04  a parameter without a type: the caller guesses what kind of value to pass.
- PR07  a parameter without a description: a name and a type do not say what it does or its unit.
- PR10  ``name: type`` without the space before the colon: numpydoc reads it as one unknown name.
- RT01  a function that returns a value has no Returns section: the caller guesses what comes back.
- RT03  a returned value without a description: a type alone does not say what the value means.

Three readings of the signature, where numpydoc's plain ``inspect.signature`` misleads:

- a class from the C++ extension has no Python signature: its parameters are read from the
  first line pybind11 writes in ``__init__.__doc__``;
- an enumeration or a protocol is not constructed by its users: it has no parameters;
- a dataclass's fields are its parameters and its attributes: documenting them once, under
  ``Parameters`` or under ``Attributes``, documents both.

A docstring numpydoc parses with a warning (a section heading it cannot read) fails too.
"""

from __future__ import annotations

import ast
import dataclasses
import enum
import importlib
import inspect
import pkgutil
import warnings

import pytest
from numpydoc.docscrape import get_doc_object
from numpydoc.validate import Validator, validate

import rtdsst

#: The numpydoc error codes the public API must be free of (why each: the module docstring).
CHECKED_CODES = ("GL08", "SS01", "PR01", "PR02", "PR04", "PR07", "PR10", "RT01", "RT03")


def _public_api() -> dict[str, object]:
    """The public classes and functions, by the dotted name of their definition."""
    found: dict[str, object] = {}
    for info in sorted(pkgutil.walk_packages(rtdsst.__path__, "rtdsst."), key=lambda m: m.name):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue  # private modules and ``__main__`` (which runs its command on import)
        module = importlib.import_module(info.name)
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            defined_in = getattr(obj, "__module__", None) or ""
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            if defined_in != "rtdsst" and not defined_in.startswith("rtdsst."):
                continue  # re-exported from another package
            found.setdefault(f"{defined_in}.{obj.__qualname__}", obj)
    return found


def _pybind_parameters(cls: type) -> tuple[str, ...] | None:
    """The parameter names in pybind11's ``__init__(self: X, a: T, b: T = v) -> None`` line, or None."""
    doc = getattr(cls.__init__, "__doc__", None) or ""
    first = doc.lstrip().splitlines()[0] if doc.strip() else ""
    if not first.startswith("__init__("):
        return None  # no pybind11 signature (or several overloads)
    try:
        tree = ast.parse(f"def f{first[len('__init__'):]}: pass")
    except SyntaxError:
        return None
    arguments = tree.body[0].args
    names = [a.arg for a in (*arguments.posonlyargs, *arguments.args, *arguments.kwonlyargs)]
    if arguments.vararg:
        names.append("*" + arguments.vararg.arg)
    if arguments.kwarg:
        names.append("**" + arguments.kwarg.arg)
    return tuple(names[1:] if names and names[0] == "self" else names)


class _ApiValidator(Validator):
    """numpydoc's validator with the three readings of the signature of the module docstring."""

    def __init__(self, obj_name):
        super().__init__(get_doc_object(obj_name))  # numpydoc passes the object itself as ``obj_name``

    @property
    def signature_parameters(self):
        obj = self.obj
        if inspect.isclass(obj):
            if issubclass(obj, enum.Enum) or getattr(obj, "_is_protocol", False):
                return ()
            try:
                inspect.signature(obj)
            except (TypeError, ValueError):
                return _pybind_parameters(obj) or ()
        return super().signature_parameters

    @property
    def doc_all_parameters(self):
        documented = super().doc_all_parameters
        if inspect.isclass(self.obj) and dataclasses.is_dataclass(self.obj):
            fields = {f.name for f in dataclasses.fields(self.obj) if f.init}
            for name, entry in self._doc_parameters(["Attributes"]).items():
                if name in fields:
                    documented.setdefault(name, entry)
        return documented


def _errors(obj) -> list[tuple[str, str]]:
    """numpydoc's (code, message) pairs for ``obj`` in ``CHECKED_CODES``; a docstring it cannot parse is one."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        errors = validate(obj, validator_cls=_ApiValidator)["errors"]
    found = [(code, message) for code, message in errors if code in CHECKED_CODES]
    found += [("parse", str(w.message).splitlines()[0]) for w in caught]
    return found


PUBLIC_API = _public_api()


@pytest.mark.parametrize("name", sorted(PUBLIC_API))
def test_public_docstring(name):
    errors = _errors(PUBLIC_API[name])
    if errors:
        pytest.fail(f"{name}: " + "; ".join(f"{code} {message}" for code, message in errors), pytrace=False)


def test_the_walk_finds_the_public_api():
    """The walk reaches the package's modules, keeps one entry per object and leaves out what is not rtdsst's."""
    assert len(PUBLIC_API) > 100, len(PUBLIC_API)
    assert "rtdsst.config.loader.load_config" in PUBLIC_API
    assert "rtdsst._soil_kernel.StateSpaceKernel" in PUBLIC_API  # the C++ extension's, re-exported
    assert all(name.startswith("rtdsst.") for name in PUBLIC_API)
    assert len(set(map(id, PUBLIC_API.values()))) == len(PUBLIC_API)


def _undocumented(dt, n_steps):
    """Run the loop."""


def _bare(x):
    pass


def _unreturned(x: float) -> float:
    """Double a value.

    Parameters
    ----------
    x : float
        The value.
    """
    return 2 * x


def _bad_heading(x: float) -> None:
    """Use a value.

    Parameters (all of them)
    ----------
    x : float
        The value.
    """


def _misdocumented(dt: float, step: int) -> None:
    """Step once.

    Parameters
    ----------
    dt : float
    steps: int
        The step.
    """


@dataclasses.dataclass(frozen=True)
class _Fields:
    """Two fields, one documented as an attribute.

    Attributes
    ----------
    a : float
        The first [s].
    """

    a: float
    b: float


def test_the_check_finds_bad_docstrings():
    """The checker fails on docstrings that leave a caller guessing (so the test above can fail)."""
    assert {code for code, _ in _errors(_undocumented)} == {"PR01"}
    assert {code for code, _ in _errors(_misdocumented)} == {"PR01", "PR02", "PR07", "PR10"}
    assert _errors(_Fields) == [("PR01", "Parameters {'b'} not documented")]
    assert {code for code, _ in _errors(_bare)} == {"GL08"}
    assert {code for code, _ in _errors(_unreturned)} == {"RT01"}
    assert "parse" in {code for code, _ in _errors(_bad_heading)}


def test_the_extension_classes_parameters_are_read():
    """pybind11's signature line gives the C++ constructors' parameters, keyword-only ones included."""
    from rtdsst._soil_kernel import CommandGovernor, StateSpaceKernel

    assert _pybind_parameters(CommandGovernor) == ("stroke", "velocity", "acceleration", "dt")
    assert _pybind_parameters(StateSpaceKernel) == ("A", "B", "C", "D", "dt", "method", "on_unstable", "modal",
                                                    "diagonalize")
