"""Sphinx configuration of eelenv's API reference (built from the docstrings).

    .venv/bin/python -m sphinx -W --keep-going -b html docs/api results/api

CI builds it with warnings as errors (``.ci/run``).
"""

project = "eelenv"
author = "the eelenv developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
napoleon_google_docstring = False
napoleon_numpy_docstring = True
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_typehints = "description"
autodoc_member_order = "bysource"
# Optional dependencies are not needed to read the docstrings.
autodoc_mock_imports = ["casadi", "clarabel", "torch", "stable_baselines3", "sb3_contrib",
                        "minari", "optuna", "rliable", "matplotlib", "dask", "distributed",
                        "numba", "yaml", "h5py", "tensorboard"]
exclude_patterns = ["_build"]
html_theme = "alabaster"
napoleon_use_ivar = True  # dataclass fields: documented once, by autodoc
autodoc_inherit_docstrings = False  # gymnasium.Env's Google-style docstrings are not ours
# Type fields give array shapes, "ndarray (T + 1, n)", whose letters Sphinx tries to link
# to any attribute of that name (Scene.n, Spectrum.n): not a reference, not a warning.
suppress_warnings = ["ref.python"]


def _is_row(line):
    t = line.strip()
    return len(t) > 1 and t.startswith("|") and t.endswith("|")


def _escape_bars(app, what, name, obj, options, lines):
    """The docstrings write |x| for absolute values and norms (plain math, read in a
    terminal too) and some hold markdown tables; reST would read |x| as a substitution.
    Bars are escaped, and a run of markdown table rows becomes a literal block."""
    out, i = [], 0
    literal = None  # the indent of the "::" line whose literal block this is
    while i < len(lines):
        line = lines[i]
        depth = len(line) - len(line.lstrip())
        if literal is not None and line.strip() and depth <= literal:
            literal = None
        if literal is not None:  # shown verbatim: nothing to escape
            out.append(line)
            i += 1
            continue
        if line.rstrip().endswith("::"):
            literal = depth
        j = i
        while j < len(lines) and _is_row(lines[j]):
            j += 1
        if j - i >= 2:  # a markdown table: shown as it is written
            indent = lines[i][:len(lines[i]) - len(lines[i].lstrip())]
            out += ["", indent + ".. code-block:: text", ""]
            out += [indent + "   " + ln.strip() for ln in lines[i:j]] + [""]
            i = j
            continue
        # escape outside ``inline literals`` only (a literal shows its backslash)
        parts = lines[i].split("``")
        out.append("``".join(p if k % 2 else p.replace("|", "\\|")
                             for k, p in enumerate(parts)))
        i += 1
    lines[:] = out


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)
