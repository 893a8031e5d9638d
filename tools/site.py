"""Build the notebooks as a static website: `./dev site` (or `python tools/site.py [SITE_DIR]`).

mkdocs with mkdocs-jupyter (configured in mkdocs.yml) renders the notebooks as they were
executed and kept in notebooks/*.ipynb; nothing is executed here. The pages are staged in a
temporary folder first:

- docs_site/ (the front page),
- README.md as readme.md, with the pictures it shows (docs/*.png),
- every notebooks/*.ipynb, in name order (the lesson, 00, first), its links to other
  notebooks made links to their pages (`site_links`), with ipywidgets' saved state left
  out: that state only works with the widget manager's JavaScript from a CDN, which a
  reader without network (or a test browser) cannot load. The lesson's kernel-free
  sliders are plain HTML in its kept output and stay.
"""

import json
import logging
import re
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"


def without_widgets(nb: dict) -> dict:
    """The notebook without saved widget state or widget views (outputs that need a kernel)."""
    nb["metadata"].pop("widgets", None)
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            cell["outputs"] = [o for o in cell.get("outputs", []) if WIDGET_VIEW not in o.get("data", {})]
    return nb


# A link between notebooks, `[the lesson](00_lesson.ipynb)` or with a `#section`, as it
# works in Jupyter: on the site the page is `00_lesson.html` (mkdocs rewrites the links of
# its markdown pages, mkdocs-jupyter not those in a notebook's cells).
NOTEBOOK_LINK = re.compile(r"\]\((\d\d_\w+)\.ipynb(#[^)\s]*)?\)")


def site_links(nb: dict) -> dict:
    """The notebook with its links to other notebooks pointing at their pages."""
    for cell in nb["cells"]:
        if cell["cell_type"] == "markdown":
            text = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
            cell["source"] = NOTEBOOK_LINK.sub(lambda m: f"]({m[1]}.html{m[2] or ''})", text)
    return nb


def stage(docs: Path) -> list[str]:
    """Copy the site's sources into `docs`; the notebooks' file names, in order."""
    shutil.copytree(ROOT / "docs_site", docs, dirs_exist_ok=True)
    shutil.copy(ROOT / "README.md", docs / "readme.md")
    (docs / "docs").mkdir(exist_ok=True)
    for picture in (ROOT / "docs").glob("*.png"):
        shutil.copy(picture, docs / "docs" / picture.name)
    names = []
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        nb = site_links(without_widgets(json.loads(path.read_text(encoding="utf-8"))))
        (docs / path.name).write_text(json.dumps(nb), encoding="utf-8")
        names.append(path.name)
    return names


def build(site_dir: Path | str = ROOT / "site") -> list[Path]:
    """Build the website into `site_dir` (replaced); the HTML pages made, notebooks first."""
    from mkdocs.commands.build import build as mkdocs_build
    from mkdocs.config import load_config

    site_dir = Path(site_dir).resolve()
    with tempfile.TemporaryDirectory(prefix="fitkoch-site-") as tmp:
        docs = Path(tmp) / "docs"
        notebooks = stage(docs)
        nav = [{"Home": "index.md"}, {"Notebooks": notebooks}, {"README": "readme.md"}]
        config = load_config(str(ROOT / "mkdocs.yml"), docs_dir=str(docs), site_dir=str(site_dir), nav=nav)
        if site_dir.exists():
            shutil.rmtree(site_dir)
        mkdocs_build(config)
    pages = [site_dir / (Path(name).stem + ".html") for name in notebooks]
    pages += [site_dir / "index.html", site_dir / "readme.html"]
    missing = [str(p) for p in pages if not p.is_file()]
    if missing:
        raise RuntimeError(f"the site build did not make: {', '.join(missing)}")
    return pages


if __name__ == "__main__":
    logging.basicConfig(format="site: %(message)s", level=logging.WARNING)
    logging.getLogger("mkdocs").setLevel(logging.INFO)     # mkdocs' own progress and warnings
    logging.getLogger("traitlets").setLevel(logging.ERROR)  # nbconvert's notes on figures' alt text
    pages = build(sys.argv[1] if len(sys.argv) > 1 else ROOT / "site")
    print(f"site: {len(pages)} pages in {pages[0].parent}/ (open index.html)")
