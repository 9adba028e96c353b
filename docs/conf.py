# Sphinx configuration of the perifem documentation (Markdown pages through MyST).
# Build: `make docs` (HTML under docs/_build/html); the pages' generated parts: docs/generate.py.
project = "perifem"
author = "perifem contributors"
extensions = ["myst_parser"]
source_suffix = {".md": "markdown"}
master_doc = "index"
exclude_patterns = ["_build", "README.md"]
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]
html_theme = "alabaster"
html_static_path: list[str] = []

# Pages that other parts of the project contribute (PeriDEM parity): listed in the index's
# toctree where the marker line stands, when the page exists.
OPTIONAL_PAGES = ["peridem"]


def _optional_pages(app, docname: str, source: list[str]) -> None:
    if docname == "index":
        from pathlib import Path

        present = [p for p in OPTIONAL_PAGES if (Path(app.srcdir) / f"{p}.md").exists()]
        source[0] = source[0].replace("%optional-pages%\n", "".join(f"{p}\n" for p in present))


def setup(app) -> None:
    app.connect("source-read", _optional_pages)
