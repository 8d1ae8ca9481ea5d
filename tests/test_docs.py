"""The documentation stays true: the sweep example loads and names every parameter, and
every docs/ reference in the code points at a file and heading that exist."""

import re
import tomllib
from pathlib import Path

import pytest

from dwknn_mj.config import RunConfig, _field_index
from dwknn_mj.sweep import expand, load_grid

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


def sweep_example() -> str:
    text = (DOCS / "sweeps.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_the_sweep_example_loads_expands_and_names_every_parameter(tmp_path):
    grid_file = tmp_path / "grid.toml"
    grid_file.write_text(sweep_example())
    base, grid = load_grid(grid_file)
    runs = expand(base, grid)
    assert len(runs) == 32
    named = set(base) | set(grid) | {"seed"}
    settable = {k for k in _field_index(RunConfig()) if "." in k and not k.startswith("run.")}
    settable -= {"controller.selection"}  # the same key as controller.name, older spelling
    missing = {k for k in settable if k not in named and k.split(".", 1)[1] not in named}
    assert not missing, f"docs/sweeps.md has no example of {sorted(missing)}"


def heading_anchor(heading: str) -> str:
    """GitHub's anchor for a Markdown heading."""
    a = heading.strip().lower()
    a = re.sub(r"[^\w\- ]", "", a)
    return a.replace(" ", "-")


def references():
    pattern = re.compile(r"docs/([\w\-]+\.md)(?:#([\w\-]+))?")
    for path in [*REPO.glob("dwknn_mj/**/*.py"), *REPO.glob("models/*.xml"), REPO / "README.md",
                 *REPO.glob("experiments/*"), *DOCS.glob("*.md")]:
        if path.is_file():
            for m in pattern.finditer(path.read_text()):
                yield str(path.relative_to(REPO)), m.group(1), m.group(2) or ""


@pytest.mark.parametrize("where, doc, anchor", sorted(set(references()), key=str))
def test_every_docs_reference_points_at_a_real_section(where, doc, anchor):
    target = DOCS / doc
    assert target.is_file(), f"{where} refers to docs/{doc}, which does not exist"
    if anchor:
        anchors = {heading_anchor(h) for h in re.findall(r"^#+ (.*)$", target.read_text(), re.M)}
        assert anchor in anchors, f"{where} refers to docs/{doc}#{anchor}; headings: {sorted(anchors)}"


def test_no_reference_to_a_spec_the_repository_does_not_hold():
    stale = re.compile(r"SPEC(\.md| section)|DESIGN\.md")
    hits = [str(p.relative_to(REPO)) for p in [*REPO.glob("dwknn_mj/**/*.py"),
                                                 *REPO.glob("models/*.xml"), REPO / "README.md",
                                                 *REPO.glob("experiments/*"), *REPO.glob("tests/*.py")]
            if p.is_file() and p.name != "test_docs.py" and stale.search(p.read_text())]
    assert not hits, f"stale SPEC/DESIGN references in {hits}"


def test_toml_of_the_example_is_plain_toml():
    data = tomllib.loads(sweep_example())
    assert set(data) == {"base", "grid"}
