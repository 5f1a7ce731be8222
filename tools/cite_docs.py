"""Rewrite the model citations "SPEC §n" as "docs/model.md §n" in the Python files.

The model used to live outside the repository (``../shared/SPEC.md``); it is now
``docs/model.md``, whose headings keep the same section numbers, so a citation
changes its target and not its meaning. Dry run by default: print every line that
would change and the count; ``--write`` rewrites the files (atomically);
``--check`` exits 1 when anything is left to rewrite (for CI).

    python tools/cite_docs.py                 # dry run over the repository
    python tools/cite_docs.py --write         # apply
    python tools/cite_docs.py --check         # exit 1 if a "SPEC §" citation remains

Lines that the rewrite would push beyond ``LINE_LENGTH`` columns (ruff's limit
in ``pyproject.toml``) are listed separately: re-wrap them by hand after
``--write``.

The same module defines what a citation is (:data:`CITATION`) for
``tests/test_docs.py``, which checks that every cited section exists.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: "SPEC §2.3" (any whitespace between) → "docs/model.md §2.3".
OLD = re.compile(r"\bSPEC(\s+)§")
NEW = r"docs/model.md\1§"
#: A section citation: "§2", "§2.3", "§2.3–2.4" or "§2–3" (a range names both ends).
CITATION = re.compile(r"§\s*(\d+(?:\.\d+)*)(?:\s*[–-]\s*(\d+(?:\.\d+)*))?")
#: ruff's line length (pyproject.toml [tool.ruff]).
LINE_LENGTH = 100
#: Folders never scanned: environments, caches, outputs, version control.
SKIP_DIRS = frozenset({".venv", "venv", ".git", "node_modules", "build", "dist", "results",
                       "runs", "__pycache__", ".mypy_cache", ".ruff_cache", ".pytest_cache",
                       ".hypothesis"})


def source_files(root: Path = ROOT, suffixes: Sequence[str] = (".py",)) -> Iterator[Path]:
    """Files under ``root`` ending in ``suffixes``, skipping :data:`SKIP_DIRS`,
    hidden folders and ``*.egg-info``, in a stable order."""
    for here, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS and not d.startswith(".")
                         and not d.endswith(".egg-info"))
        for name in sorted(files):
            if name.endswith(tuple(suffixes)):
                yield Path(here) / name


def cited_sections(text: str) -> list[str]:
    """Every section number cited in ``text`` ("§2.3–2.4" gives "2.3" and "2.4")."""
    out: list[str] = []
    for m in CITATION.finditer(text):
        out.extend(g for g in m.groups() if g)
    return out


@dataclass(frozen=True)
class Change:
    """One line that the rewrite changes."""

    path: Path
    line: int
    old: str
    new: str

    @property
    def too_long(self) -> bool:
        return len(self.new) > LINE_LENGTH >= len(self.old)


def rewrite(text: str) -> tuple[str, int]:
    """``text`` with every "SPEC §" made "docs/model.md §", and the number of rewrites."""
    return OLD.subn(NEW, text)


def changes(path: Path) -> list[Change]:
    """The lines of ``path`` that :func:`rewrite` changes (one entry per line)."""
    out = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        new, count = rewrite(line)
        if count:
            out.append(Change(path, i, line, new))
    return out


def run(root: Path = ROOT, *, write: bool = False) -> tuple[int, int, list[Change]]:
    """Rewrite (or, without ``write``, only find) the citations in ``root``'s .py files.

    Returns (citations, files, changed lines); with ``write`` the files are replaced
    atomically (temporary file + rename, :func:`eelenv.io.atomic_write_bytes`).
    """
    total, files, lines = 0, 0, []
    itself = {Path(__file__).resolve(), (root / "tools" / "cite_docs.py").resolve()}
    for path in source_files(root):
        if path.resolve() in itself:
            continue  # this tool names the old form on purpose
        text = path.read_text(encoding="utf-8")
        new, count = rewrite(text)
        if not count:
            continue
        total += count
        files += 1
        lines.extend(changes(path))
        if write:
            from eelenv.io import atomic_write_bytes

            atomic_write_bytes(path, new.encode("utf-8"))
    return total, files, lines


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the files")
    ap.add_argument("--check", action="store_true",
                    help="exit 1 when any 'SPEC §' citation is left")
    ap.add_argument("--root", type=Path, default=ROOT, help="repository root")
    args = ap.parse_args(argv)
    if args.write and args.check:
        raise ValueError("--write and --check exclude each other")
    total, files, lines = run(args.root, write=args.write)
    for c in lines:
        print(f"{c.path.relative_to(args.root)}:{c.line}: {c.new.strip()}")
    long = [c for c in lines if c.too_long]
    verb = "rewrote" if args.write else "would rewrite"
    print(f"{verb} {total} citation(s) on {len(lines)} line(s) in {files} file(s)")
    if long:
        print(f"{len(long)} line(s) would exceed {LINE_LENGTH} columns; re-wrap them:")
        for c in long:
            print(f"  {c.path.relative_to(args.root)}:{c.line} ({len(c.new)} columns)")
    return 1 if args.check and total else 0


if __name__ == "__main__":
    sys.exit(main())
