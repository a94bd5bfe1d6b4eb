"""Sphinx configuration of the documentation site (``make docs``; ``make test`` builds it with
warnings as errors)."""

from __future__ import annotations

import sys

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from pathlib import Path

from sphinx.ext.napoleon.docstring import GoogleDocstring

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

project = "perimeter-defense"
author = "perimeter-defense contributors"
release = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
version = release
copyright = "the perimeter-defense contributors, MIT licence"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinxarg.ext",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
# generated outputs kept in docs/ (study tables, run logs) are data, not pages
exclude_patterns = ["_build", "results", "mappo", "quadrotor.md"]

myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
# members defined in each module only: the packages re-export names documented where they live
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_custom_sections = ["Shapes"]


def _attribute_prose(self: GoogleDocstring) -> list[str]:
    """Attribute docstrings and ``#:`` comments in this package are prose; napoleon would read
    a first line such as "How defenders move: points or quadrotors" as ``type: description``."""
    return self._consume_to_end()


GoogleDocstring._parse_attribute_docstring = _attribute_prose  # type: ignore[method-assign]

html_theme = "furo"
html_title = f"perimeter-defense {release}"
html_static_path: list[str] = []
