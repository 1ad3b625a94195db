"""Command-line options made from a config dataclass: one option per field, named
``--kebab-name``, with the field's type and default and the field's docstring as its help, so
that a default lives in the dataclass alone."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import re
import textwrap


def whole(text: str) -> int:
    """An integer, also written as a float (``1e6``)."""
    try:
        return int(text)
    except ValueError:
        value = float(text)
        if not value.is_integer():
            raise
        return int(value)


whole.__name__ = "int"          # argparse's message: "invalid int value"


def ints(text: str) -> tuple[int, ...]:
    """Comma-separated integers (``64,128``; layer sizes) as a tuple."""
    try:
        return tuple(whole(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers like 64,64, got {text!r}") from None


_TYPES = {"int": whole, "float": float, "str": str, "tuple[int, ...]": ints}


def _shown(value) -> str:
    """A default as it is typed on the command line (a tuple: ``64,128``)."""
    return ",".join(str(v) for v in value) if isinstance(value, tuple) else str(value)


def field_docs(cls) -> dict[str, str]:
    """The docstring below each field of dataclass ``cls`` and its bases, on one line, reST
    roles and literals reduced to their text."""
    docs = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        except (OSError, TypeError):
            continue
        for field, doc in zip(body, body[1:]):
            if (isinstance(field, ast.AnnAssign) and isinstance(field.target, ast.Name)
                    and isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant)
                    and isinstance(doc.value.value, str)):
                text = re.sub(r":\w+:`~?([^`]*)`", r"\1", " ".join(doc.value.value.split()))
                docs[field.target.id] = text.replace("``", "")
    return docs


def flag_name(field: str, default, flags: dict) -> str:
    """The option of ``field``: ``flags[field]``, else ``--field-name`` (a switch whose default
    is True: ``--no-field-name``)."""
    if field in flags:
        return flags[field]
    return "--" + ("no-" if default is True else "") + field.replace("_", "-")


def add_fields(p: argparse.ArgumentParser, cls, names, flags: dict | None = None,
               prefix: str = "", defaults=None) -> None:
    """One option of ``p`` per field of dataclass ``cls`` in ``names``, its value in
    ``args.<prefix><field>``: ``--kebab-prefix-name`` (``flags``: field → another option
    name), typed and defaulted as the field, helped by its docstring. A bool field is a switch
    that flips its default; a ``tuple[int, ...]`` one takes ``64,128``. ``defaults``: an
    instance of ``cls`` whose values are the defaults (a command line's preset of it; default:
    the class defaults). ``prefix`` keeps apart the like-named fields of two classes."""
    flags, docs = flags or {}, field_docs(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name in names:
        f = fields[name]
        default = f.default if defaults is None else getattr(defaults, name)
        flag = flag_name(prefix + name, default, {prefix + k: v for k, v in flags.items()})
        doc = docs.get(name, name.replace("_", " ")).replace("%", "%%")
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        if kind == "bool":
            p.add_argument(flag, dest=prefix + name, default=default,
                           action="store_false" if default else "store_true",
                           help=f"sets {name} to False; {name}: {doc}" if default else doc)
        else:
            p.add_argument(flag, dest=prefix + name, type=_TYPES[kind], default=default,
                           metavar=flag.lstrip("-").replace("-", "_").upper(),
                           help=f"{doc} (default {_shown(default).replace('%', '%%')})")


def values(args, cls, names, prefix: str = "") -> dict:
    """The fields of ``cls`` in ``names`` as ``args`` holds them (see :func:`add_fields`)."""
    fields = {f.name for f in dataclasses.fields(cls)}
    return {name: getattr(args, prefix + name) for name in names if name in fields}


def default(cls, name: str):
    """Field ``name``'s default in dataclass ``cls``."""
    return next(f.default for f in dataclasses.fields(cls) if f.name == name)
