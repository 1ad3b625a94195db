"""The packages' boundaries, read from the source with ``ast`` (nothing imported): ``eval.py``
builds what it evaluates from the systems' packages, not from the training command lines, and
no module uses another package's ``_private`` name."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the project's own top-level packages and scripts (tests may reach into what they test)
SOURCES = ("mjxa2", "envs_mjx", "bench", "experiments", "train.py", "eval.py")
OWN = ("mjxa2", "envs_mjx", "bench", "experiments")


def sources():
    """Every project source file."""
    for name in SOURCES:
        path = ROOT / name
        yield from [path] if path.is_file() else sorted(path.rglob("*.py"))


def package(path: Path) -> str:
    """The dotted package a source file belongs to (its folder; "" for a top-level script)."""
    return ".".join(path.relative_to(ROOT).parent.parts)


def owner(module: str) -> str:
    """The package whose names ``module``'s names are: the module itself where it is a
    package (a folder), else the package holding it."""
    return module if (ROOT / module.replace(".", "/")).is_dir() else module.rpartition(".")[0]


def imports(path: Path):
    """``(line, module, name or None, bound name, what it is bound to)`` of every import in
    ``path``, relative ones resolved (``import a.b`` binds ``a`` to ``a``)."""
    here = package(path).split(".")
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                top = a.name.split(".")[0]
                yield node.lineno, a.name, None, a.asname or top, a.name if a.asname else top
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
            for a in node.names:
                yield node.lineno, base, a.name, a.asname or a.name, f"{base}.{a.name}"


def private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_eval_imports_no_training_cli():
    """``mjxa2/cli/eval.py`` takes only the shared helpers from ``mjxa2.cli``
    (:mod:`mjxa2.cli.common`): a run rebuilt from its config comes from the system's package
    (e.g. :mod:`mjxa2.uof.runs`)."""
    seen = set()
    for _, module, name, _, _ in imports(ROOT / "mjxa2" / "cli" / "eval.py"):
        full = module if name is None else f"{module}.{name}"
        if full == "mjxa2.cli" or full.startswith("mjxa2.cli."):
            seen.add(module if module.startswith("mjxa2.cli.") else full)
    assert seen == {"mjxa2.cli.common"}, seen


def test_no_module_uses_another_packages_private_name():
    """Across packages only public names: no ``from M import _name`` and no ``m._name`` on an
    imported project module ``m``, where ``M`` / ``m`` belongs to another package (third-party
    modules are not checked)."""
    bad = []
    for path in sources():
        own, modules = package(path), {}
        for line, src, name, bound, target in imports(path):
            if src.split(".")[0] not in OWN:
                continue
            parts = src.split(".")
            for i, part in enumerate(parts + [name] if name else parts):
                if private(part) and owner(".".join(parts[:i] or parts[:1])) != own:
                    bad.append(f"{path.relative_to(ROOT)}:{line}: "
                               + (f"from {src} import {name}" if name else f"import {src}"))
                    break
            if (ROOT / target.replace(".", "/")).is_dir() \
                    or (ROOT / f"{target.replace('.', '/')}.py").is_file():
                modules[bound] = target                   # a module: its attributes below
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and private(node.attr) \
                    and isinstance(node.value, ast.Name) and node.value.id in modules \
                    and owner(modules[node.value.id]) != own:
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: "
                           f"{node.value.id}.{node.attr} ({modules[node.value.id]})")
    assert not bad, "\n".join(bad)
