"""What the README and the documentation pages cite exists: modules, files, make targets and
commands; the README's Python example runs."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import io
import re
from pathlib import Path

from perimeter_defense.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PACKAGE = ROOT / "src" / "perimeter_defense"

#: Folders of the repository a cited path may start with; anything else (``runs/``,
#: ``report/``, ``game.npz``) is an output a command writes.
TOP_FOLDERS = ("src", "docs", "scripts", "tests", "examples", ".ci")
#: The package's layer folders, which pages cite without ``src/perimeter_defense/``.
LAYER_FOLDERS = ("sim", "policies", "learn", "experiments", "plotting", "cli", "env", "pretrained")


def _code(text: str) -> list[str]:
    """Every inline code span and fenced block of a Markdown page."""
    blocks = re.findall(r"^(`{3,})[^\n]*\n(.*?)^\1", text, flags=re.S | re.M)
    rest = re.sub(r"^(`{3,})[^\n]*\n.*?^\1", "", text, flags=re.S | re.M)
    return [body for _, body in blocks] + re.findall(r"`([^`\n]+)`", rest)


def _cited(pattern: str, code_only: bool = True) -> list[tuple[str, str]]:
    """``(page, match)`` for every match of ``pattern`` in the pages' code (or whole text)."""
    found = []
    for page in PAGES:
        text = page.read_text()
        for chunk in _code(text) if code_only else [text]:
            found += [(page.name, m) for m in re.findall(pattern, chunk)]
    return sorted(set(found))


def _resolves(dotted: str) -> bool:
    """A module, or an attribute (chain) of the longest module prefix of ``dotted``."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        name = ".".join(parts[:cut])
        try:
            if importlib.util.find_spec(name) is None:
                continue
        except ModuleNotFoundError:
            continue
        obj = importlib.import_module(name) if cut < len(parts) else None
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_cited_modules_exist():
    # a dotted name, not the stem of a file in a path (``conf/perimeter_defense.yaml``)
    cited = _cited(r"(?<![/\w])perimeter_defense(?:\.[A-Za-z_]\w*)+", code_only=False)
    assert cited, "no module cited: the pattern is wrong"
    missing = [(page, name) for page, name in cited if not _resolves(name.rstrip("."))]
    assert not missing, f"modules or names that do not exist: {missing}"


def _exists(path: str, page: str) -> bool:
    """A file or folder of the repository; ``sim/bounds.MAX_STEPS`` is a name in a module, and
    an upper-case last part (``tests/FILE``) a placeholder."""
    path = path.rstrip(".,:;)")
    first = path.split("/", 1)[0]
    if path.rsplit("/", 1)[-1].isupper():
        return (ROOT / path).parent.exists()
    if first in LAYER_FOLDERS and not path.endswith(".py") and "." in path:
        return _resolves("perimeter_defense." + path.replace("/", "."))
    if first in LAYER_FOLDERS:
        candidates = [PACKAGE / path]
    elif page != "README.md" and first not in TOP_FOLDERS:
        candidates = [ROOT / "docs" / path]
    else:
        candidates = [ROOT / path]
    for candidate in candidates:
        if "*" in path:
            if list(candidate.parent.glob(candidate.name)):
                return True
        elif candidate.exists():
            return True
    return False


def test_cited_files_exist():
    folders = "|".join(re.escape(f) for f in TOP_FOLDERS + LAYER_FOLDERS)
    in_code = _cited(rf"(?<![\w./-])(?:{folders})/[\w./*-]*[\w*]")
    in_code += _cited(r"(?<![\w./-])perimeter_defense/[\w./-]*\w")
    links = []
    for page in PAGES:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if not re.match(r"[a-z]+:", target) and not target.startswith("#"):
                links.append((page.name, target.split("#", 1)[0]))
    assert in_code and links, "no path cited: the patterns are wrong"
    missing = []
    for page, path in in_code:
        if path.startswith("perimeter_defense/"):
            path = "src/" + path
        if not _exists(path, page):
            missing.append((page, path))
    for page, target in links:
        base = ROOT if page == "README.md" else ROOT / "docs"
        if not (base / target).exists():
            missing.append((page, target))
    assert not missing, f"files cited that do not exist: {missing}"


def test_cited_python_file_names_exist():
    """A bare ``name.py`` (``io.py``, ``torchrl_batched.py``) names a file of the repository."""
    names = {
        path.name
        for folder in ("src", "scripts", "tests", "examples", "docs")
        for path in (ROOT / folder).rglob("*.py")
    }
    cited = _cited(r"(?<![\w./-])(\w+\.py)\b")
    assert cited, "no Python file cited: the pattern is wrong"
    missing = [(page, name) for page, name in cited if name not in names]
    assert not missing, f"Python files that the repository does not have: {missing}"


def test_cited_make_targets_exist():
    makefile = (ROOT / "Makefile").read_text()
    targets = set(re.findall(r"^([\w.-]+):", makefile, flags=re.M))
    cited = _cited(r"(?:^|[\s;(&|])make ([a-z][\w-]*)")
    assert cited, "no make target cited: the pattern is wrong"
    missing = [(page, t) for page, t in cited if t not in targets]
    assert not missing, f"make targets that the Makefile does not have: {missing}"


def _commands() -> set[str]:
    parser = build_parser()
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return {name for action in actions for name in action.choices}


def test_cited_commands_exist():
    commands = _commands()
    cited = _cited(r"\bperimeter-defense ([a-z][\w-]*)")
    assert cited, "no command cited: the pattern is wrong"
    missing = [(page, c) for page, c in cited if c not in commands]
    assert not missing, f"perimeter-defense commands that the parser does not have: {missing}"


def test_readme_python_example_runs_and_prints_what_the_readme_shows():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```\n+```text\n(.*?)^```", text, flags=re.S | re.M)
    assert blocks, "the README has no Python example followed by its output"
    for code, expected in blocks:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
        assert out.getvalue() == expected


def test_modules_cited_in_the_code_exist():
    """Dotted names in the package's own docstrings and comments (``perimeter_defense.x.y``)
    name modules and attributes that exist."""
    pattern = re.compile(r"(?<![/\w])perimeter_defense(?:\.[A-Za-z_]\w*)+")
    files = ("yaml", "json", "py", "pt", "md")  # a file name, not a module
    cited = set()
    for path in sorted(PACKAGE.rglob("*.py")):
        for name in pattern.findall(path.read_text(encoding="utf-8")):
            if name.rsplit(".", 1)[-1] in files:
                continue
            cited.add((path.relative_to(PACKAGE).as_posix(), name.rstrip(".")))
    assert cited, "no module cited: the pattern is wrong"
    missing = sorted((page, name) for page, name in cited if not _resolves(name))
    assert not missing, f"modules or names that do not exist: {missing}"


def test_the_layer_table_lists_every_module_of_the_package():
    """docs/development.md's table of layers names every module, each in its package's row."""
    text = (ROOT / "docs" / "development.md").read_text()
    table = [line for line in text.splitlines() if line.startswith("| ")]
    package = ROOT / "src" / "perimeter_defense"
    missing = []
    for path in sorted(package.rglob("*.py")):
        if path.name == "__init__.py":
            continue
        folder = path.parent.relative_to(package)
        if folder == Path("."):
            cited = any(f"`{path.name}`" in line for line in table)
        else:
            cited = any(
                f"`{folder}/`" in line and f"`{path.stem}`" in line.split(f"`{folder}/`", 1)[1]
                for line in table
            )
        if not cited:
            missing.append(str(path.relative_to(package)))
    assert not missing, f"modules missing from the layer table of docs/development.md: {missing}"
