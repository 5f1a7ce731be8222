"""Keep the record of finished training runs where it outlives the machine.

    python -m eelenv.training.archive runs/ladder --into docs/runs/ladder

A run folder of :mod:`eelenv.training.train` holds checkpoints and models of
megabytes, and lives where the run was made. What the aggregate
(:mod:`eelenv.training.aggregate`) reads of it is small: ``summary.json`` (config,
steps, wall seconds, the final and the validation-chosen model's held-out scores,
the references) and ``eval.csv`` (the held-out score over training). This command
copies those two files of every finished run below RUN_DIRS to
``INTO/<algo>/<rung id>/seed<k>/``, a folder the aggregate reads like any run
folder, so that the tables and figures in docs/ can be recomputed from the
repository alone. (Runs whose folders are gone keep only their final scores, in
the aggregate's ``scores.csv``: see ``TRANSCRIBED``.)

The names in a record that make its folder (``config.algo``, the rung of
``config.scene``) must be known ones (:func:`eelenv.training.config.record_name`: an
algorithm of :data:`eelenv.training.algos.ALGOS`, a ladder rung), and the folder,
resolved, must lie inside INTO: a record that would lead elsewhere is a ``ValueError``
naming it and the field, before anything is written or replaced.

Each file is written atomically. A record already archived is left alone when its
files are the same bytes, and refused (naming both) when they differ, unless
``--replace``: a rerun of the same (algorithm, rung, seed) must be a decision.

``TRANSCRIBED`` (``scores.csv`` in an archive folder) is the other kind of record:
one line per run whose folder is gone, with what was written down of it (final
and ``best/`` held-out scores, steps, where the numbers were read). The aggregate
uses those scores for the statistics; such a run has no learning curve, no wall
time and no steps-to-0.9, and the tables say so.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from .aggregate import TRANSCRIBED

__all__ = ["FILES", "TRANSCRIBED", "archive", "main"]

#: The files of a run folder that make its record.
FILES = ("summary.json", "eval.csv")


def archive(run_dirs: Sequence[str | Path], into: str | Path, *, replace: bool = False
            ) -> dict[str, list[str]]:
    """Copy the record of every finished run below ``run_dirs`` into ``into``.

    Returns ``{"written": [...], "same": [...]}`` (the records' folders). The runs are
    read as the aggregate reads them (:func:`eelenv.training.aggregate.collect`: a
    summary it would refuse is refused here, and so are two runs of the same
    (algorithm, rung, seed)); transcribed runs have no folder and are skipped. Raises
    ``ValueError`` naming RUN_DIRS for a folder without finished runs, and naming
    both folders for a record that differs from the one archived (unless ``replace``).
    """
    from eelenv.io import atomic_write_bytes

    from .aggregate import collect
    from .config import inside, record_name

    into = Path(into)
    found = {(r["algo"], r["rung"], r["seed"]): Path(r["path"])
             for r in collect(run_dirs) if r["curve"] is not None}
    if not found:
        raise ValueError(f"RUN_DIRS: no summary.json of a finished run below {list(run_dirs)}")
    plans = []
    for (algo, rung, seed), run in sorted(found.items()):
        # the names make the record's path: each a known one, the path inside INTO
        record = run / "summary.json"
        record_name(algo, "algo", record=record, field="config.algo")
        record_name(rung, "rung", record=record, field="config.scene")
        dest = inside(into, algo, rung, f"seed{seed}", record=record,
                      field="config.algo, config.scene, config.seed")
        files = {name: (run / name).read_bytes() for name in FILES if (run / name).exists()}
        old = {name: (dest / name).read_bytes() for name in FILES if (dest / name).exists()}
        if old and old != files and not replace:
            raise ValueError(f"{dest}: an archived record of ({algo}, {rung}, seed {seed}) "
                             f"differs from {run}'s; pass --replace to overwrite it")
        plans.append((dest, files, old == files))
    done: dict[str, list[str]] = {"written": [], "same": []}
    for dest, files, same in plans:  # checked all first: a refusal writes nothing
        if same:
            done["same"].append(str(dest))
            continue
        for name in FILES:
            if name not in files and (dest / name).exists():
                (dest / name).unlink()  # replaced by a run that has no such file
        for name, payload in files.items():
            atomic_write_bytes(dest / name, payload)
        done["written"].append(str(dest))
    return done


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eelenv.training.archive",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dirs", nargs="+", metavar="RUN_DIRS",
                    help="run folders, or folders below which they lie")
    ap.add_argument("--into", required=True, metavar="DIR",
                    help="the archive (e.g. docs/runs/ladder)")
    ap.add_argument("--replace", action="store_true",
                    help="overwrite archived records that differ")
    args = ap.parse_args(argv)
    try:
        done = archive(args.run_dirs, args.into, replace=args.replace)
    except ValueError as e:
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    print(f"archived {len(done['written'])} run records into {args.into} "
          f"({len(done['same'])} already there)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
