"""The docs live in the repository and stay true to it.

* every section cited as "§n" in a ``.py`` or ``.md`` file is a heading of
  docs/model.md (which keeps the model's section numbers);
* the README's quick start is exactly its two commands;
* every published table is its JSON rendered (eelenv.tables), the README a front door;
* relative links and images in the docs point at files that exist;
* ``tools/cite_docs.py`` rewrites the old citations and nothing else.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "docs" / "model.md"
DOCS = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]

#: The section numbers of the model, which the code has cited since before the
#: model moved into the repository; each must stay a heading of docs/model.md.
MODEL_SECTIONS = ("1", "2", "2.1", "2.2", "2.3", "2.4", "2.5", "3", "4", "5", "5.1", "6",
                  "7")
#: The old citation's prefix, kept out of this file's text so that
#: ``tools/cite_docs.py --write`` leaves these tests alone.
OLD = "SPEC"


def _tool():
    """tools/cite_docs.py as a module (registered first: its dataclass needs that)."""
    if "cite_docs" not in sys.modules:
        path = ROOT / "tools" / "cite_docs.py"
        spec = importlib.util.spec_from_file_location("cite_docs", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["cite_docs"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["cite_docs"]


def _headings(path: Path) -> list[str]:
    """Section numbers of the '§n' headings of a markdown file."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"#+\s+§(\d+(?:\.\d+)*)\s", line)
        if m:
            out.append(m.group(1))
    return out


def _fenced_blocks(text: str, after_heading: str) -> list[str]:
    """The fenced code blocks of the section under ``after_heading`` (to the next
    heading of the same or a higher level), each as its text between the fences."""
    lines = text.splitlines()
    level = len(after_heading) - len(after_heading.lstrip("#"))
    try:
        start = lines.index(after_heading)
    except ValueError:
        raise AssertionError(f"heading {after_heading!r} not found") from None
    end = len(lines)
    for i in range(start + 1, len(lines)):
        m = re.match(r"(#+)\s", lines[i])
        if m and len(m.group(1)) <= level:
            end = i
            break
    blocks, current = [], None
    for line in lines[start + 1:end]:
        if line.startswith("```"):
            if current is None:
                current = [line]
            else:
                current.append(line)
                blocks.append("\n".join(current))
                current = None
        elif current is not None:
            current.append(line)
    return blocks


def test_model_keeps_its_section_numbers_once_each():
    heads = _headings(MODEL)
    assert set(MODEL_SECTIONS) <= set(heads), sorted(set(MODEL_SECTIONS) - set(heads))
    assert len(heads) == len(set(heads)), f"duplicate section headings: {heads}"


def test_every_cited_section_is_a_heading_of_the_model():
    tool = _tool()
    heads = set(_headings(MODEL))
    files = list(tool.source_files(ROOT, (".py", ".md")))
    assert any(p.name == "model.py" for p in files) and any(p == MODEL for p in files)
    missing = []
    cited = 0
    for path in files:
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            for sec in tool.cited_sections(line):
                cited += 1
                if sec not in heads:
                    missing.append(f"{path.relative_to(ROOT)}:{i}: §{sec}")
    assert cited > 50  # the code cites the model everywhere; a scan finding none is broken
    assert not missing, "sections cited but not in docs/model.md:\n" + "\n".join(missing)


def test_citations_parse_ranges_and_lists():
    tool = _tool()
    assert tool.cited_sections(f"({OLD} §2–3) and §2.3–2.4; see §3, §4 and §5.1.") == [
        "2", "3", "2.3", "2.4", "3", "4", "5.1"]
    assert tool.cited_sections("no section here: § alone, 2.3 alone") == []


def test_docs_point_into_the_repository_not_at_the_old_spec():
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        assert "shared/SPEC.md" not in text, path
        assert not re.search(r"SPEC\s+§\s*\d", text), path


def test_readme_quick_start_is_exactly_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = _fenced_blocks(text, "## Quick start")
    assert blocks, "no fenced block under '## Quick start'"
    assert blocks[0] == "```bash\n./eel compare\n./eel test\n```"


def test_every_published_table_is_its_json_rendered():
    """``eelenv tables --check``: every marked table is placed once and equals what its
    JSON under docs/results renders (a hand-edited number fails here)."""
    from eelenv import tables

    assert tables.check(ROOT) == []


def _copy_docs(tmp_path):
    from eelenv import tables

    for t in tables.TABLES:
        (tmp_path / t.doc).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / t.doc).write_text((ROOT / t.doc).read_text(encoding="utf-8"),
                                      encoding="utf-8")
    res = tmp_path / tables.RESULTS
    res.mkdir(parents=True, exist_ok=True)
    for src in tables.SOURCES:
        (res / src).write_bytes((ROOT / tables.RESULTS / src).read_bytes())
    return tables


def test_a_hand_edited_table_is_caught_and_rewritten(tmp_path):
    tables = _copy_docs(tmp_path)
    readme = tmp_path / "README.md"
    text = readme.read_text(encoding="utf-8")
    cell = "| `GardenEel-v1` | 0 [0, 0], 0 |"
    assert cell in text
    readme.write_text(text.replace(cell, "| `GardenEel-v1` | 0.5 [0, 0], 0 |"),
                      encoding="utf-8")
    assert any("README.md" in p for p in tables.check(tmp_path))
    assert tables.write(tmp_path) == ["README.md"]
    assert readme.read_text(encoding="utf-8") == text and tables.check(tmp_path) == []


def test_a_table_follows_its_json(tmp_path):
    """The rendered leaderboard moves with the JSON's numbers (the table is the data's)."""
    import json

    tables = _copy_docs(tmp_path)
    path = tmp_path / tables.RESULTS / "ladder.json"
    rep = json.loads(path.read_text(encoding="utf-8"))
    rep["scenes"]["default"]["scores"]["lqr"]["score"] = 0.123456
    path.write_text(json.dumps(rep), encoding="utf-8")
    assert tables.write(tmp_path) == ["README.md"]
    assert "| `GardenEel-v1` | 0 [0, 0], 0 | " in (tmp_path / "README.md").read_text()
    assert "0.1235 [" in (tmp_path / "README.md").read_text()


def test_table_markers_are_checked(tmp_path):
    tables = _copy_docs(tmp_path)
    readme = tmp_path / "README.md"
    text = readme.read_text(encoding="utf-8")
    readme.write_text(text.replace("<!-- /table:leaderboard -->", ""), encoding="utf-8")
    with pytest.raises(ValueError, match="no closing"):
        tables.render(tmp_path, "README.md")
    readme.write_text(text.replace("table:leaderboard (", "table:nosuch ("), encoding="utf-8")
    with pytest.raises(ValueError, match="no published table 'nosuch'"):
        tables.render(tmp_path, "README.md")
    readme.write_text(text.replace("table:leaderboard (", "table:knife-edges ("),
                      encoding="utf-8")
    with pytest.raises(ValueError, match="lives in docs/ladder.md"):
        tables.render(tmp_path, "README.md")
    readme.write_text(text, encoding="utf-8")
    (tmp_path / tables.RESULTS / "ladder.json").unlink()
    with pytest.raises(ValueError, match="tables --run"):
        tables.render(tmp_path, "README.md")


def test_the_leaderboard_has_every_rung_in_ladder_order():
    from eelenv.tasks import LADDER

    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| task | passive"))
    rows = [ln for ln in lines[start + 2:] if ln.startswith("|")]
    rows = rows[:next((i for i, r in enumerate(rows) if not r.startswith("| `")), len(rows))]
    assert [row.split(" | ")[0] for row in rows[:len(LADDER)]] == [f"| `{r.id}`" for r in LADDER]


def test_the_readme_example_gives_the_leaderboards_lqr_cells():
    """The README's example, run as written, scores LQR on GardenEel-v1 as the
    leaderboard's JSON does (the same code path, the shipped references)."""
    import json

    block = _fenced_blocks((ROOT / "README.md").read_text(encoding="utf-8"), "## Example")
    assert block and block[0].startswith("```python\n")
    code = block[0].removeprefix("```python\n").removesuffix("```")
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 (our own README)
    rep = json.loads((ROOT / "docs" / "results" / "ladder.json").read_text(encoding="utf-8"))
    cell = rep["scenes"]["default"]["scores"]["lqr"]
    assert ns["score"].score == pytest.approx(cell["score"], rel=1e-9)
    assert ns["score"].survival == cell["survival"]
    assert ns["score"].ceiling_fraction == pytest.approx(cell["ceiling_fraction"], rel=1e-9)


def test_readme_is_a_front_door():
    """Under 8,000 characters, and no run history (that goes to CHANGELOG.md)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text) <= 8000, len(text)
    assert not re.search(r"\bsession", text, re.IGNORECASE)


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_and_images_exist(path):
    text = path.read_text(encoding="utf-8")
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a URL or an anchor
        if not (path.parent / target.split("#")[0]).exists():
            broken.append(target)
    assert not broken, f"{path.name}: links to missing files {broken}"


def test_cite_docs_rewrites_only_the_old_citations(tmp_path):
    tool = _tool()
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    src = pkg / "a.py"
    before = (f'"""Shape ({OLD} §2–3); the tip, {OLD} §2.1\'s conditions."""\n'
              f"# {OLD}\u00a0§7 and §3 stay; {OLD}TRUM §4 is no citation\n"
              f"x = 1  # {OLD} §5.1\n")
    src.write_text(before, encoding="utf-8")
    (pkg / "notes.md").write_text(f"{OLD} §2\n", encoding="utf-8")  # .py files only
    hidden = tmp_path / ".venv"
    hidden.mkdir()
    (hidden / "b.py").write_text(f"# {OLD} §1\n", encoding="utf-8")  # skipped
    (tmp_path / "tools").mkdir()
    itself = tmp_path / "tools" / "cite_docs.py"
    itself.write_text(f"# {OLD} §1\n", encoding="utf-8")  # the tool's own copy: skipped

    total, files, lines = tool.run(tmp_path)  # dry run
    assert (total, files, len(lines)) == (4, 1, 3)
    assert src.read_text(encoding="utf-8") == before

    total, files, _ = tool.run(tmp_path, write=True)
    assert (total, files) == (4, 1)
    assert src.read_text(encoding="utf-8") == (
        '"""Shape (docs/model.md §2–3); the tip, docs/model.md §2.1\'s conditions."""\n'
        f"# docs/model.md\u00a0§7 and §3 stay; {OLD}TRUM §4 is no citation\n"
        "x = 1  # docs/model.md §5.1\n")
    assert (pkg / "notes.md").read_text(encoding="utf-8") == f"{OLD} §2\n"
    assert (hidden / "b.py").read_text(encoding="utf-8") == f"# {OLD} §1\n"
    assert itself.read_text(encoding="utf-8") == f"# {OLD} §1\n"
    assert tool.run(tmp_path)[0] == 0  # idempotent


def test_cite_docs_command_line(tmp_path):
    (tmp_path / "a.py").write_text("# " + "x" * 88 + f" {OLD} §3\n", encoding="utf-8")
    tool = ROOT / "tools" / "cite_docs.py"

    def cli(*args):
        return subprocess.run([sys.executable, str(tool), "--root", str(tmp_path), *args],
                              capture_output=True, text=True)

    r = cli()
    assert r.returncode == 0
    assert "would rewrite 1 citation(s) on 1 line(s) in 1 file(s)" in r.stdout
    assert "a.py:1 (" in r.stdout and "exceed 100 columns" in r.stdout  # 98 → 107 columns
    assert cli("--check").returncode == 1
    assert cli("--write").returncode == 0
    assert cli("--check").returncode == 0
    assert "docs/model.md §3" in (tmp_path / "a.py").read_text(encoding="utf-8")
