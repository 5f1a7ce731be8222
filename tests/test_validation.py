"""The shared argument checks of eelenv.validation: a bad value is a ValueError (an
argparse error for command-line text) naming the argument."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from eelenv.validation import check_choice, check_finite, check_int, check_out_dir, int_arg


def test_check_int_takes_integers_and_whole_reals():
    assert check_int(5, "n") == 5 and type(check_int(np.int64(7), "n")) is int
    assert check_int(2e5, "n") == 200_000 and check_int(np.float64(-3.0), "n") == -3
    assert check_int(2**70, "n") == 2**70  # exact, not through a float
    assert check_int(3, "n", lo=3, hi=3) == 3


@pytest.mark.parametrize("bad", [1.5, math.nan, math.inf, -math.inf, True, np.bool_(False),
                                 "3", b"3", None, 1 + 0j, [1]])
def test_check_int_refuses_what_is_not_a_whole_number(bad):
    with pytest.raises(ValueError, match="^n_steps must be a whole number"):
        check_int(bad, "n_steps")


def test_exact_check_int_takes_integers_only_as_numpy_does():
    """exact=True (a Scene field, a batch size): Python's and NumPy's integers, never a
    whole real; the bounds as without it."""
    assert check_int(np.int64(3), "n", exact=True) == 3 and check_int(3, "n", exact=True) == 3
    for bad in (3.0, 2e5, True, np.bool_(True), "3", math.nan):
        with pytest.raises(ValueError, match=r"^n must be an integer, got"):
            check_int(bad, "n", exact=True)
    with pytest.raises(ValueError, match="n must be at least 4, got 3"):
        check_int(3, "n", lo=4, exact=True)
    assert check_int(3.0, "n") == 3  # without it, a whole real is taken


def test_check_int_bounds_name_the_argument_and_the_bound():
    with pytest.raises(ValueError, match=r"^episodes must be at least 2, got 1$"):
        check_int(1, "episodes", lo=2)
    with pytest.raises(ValueError, match=r"^seed must be at most 9, got 10\.0$"):
        check_int(10.0, "seed", hi=9)


def test_int_arg_is_an_argparse_type_whose_error_names_the_flag(capsys):
    ap = argparse.ArgumentParser(prog="p")
    ap.add_argument("--timesteps", type=int_arg(lo=1))
    assert ap.parse_args(["--timesteps", "2e5"]).timesteps == 200_000
    assert ap.parse_args(["--timesteps", "123456789012345678901"]).timesteps \
        == 123456789012345678901  # integer text is read exactly
    for text, why in (("1.5", "a whole number"), ("nan", "a whole number"),
                      ("inf", "a whole number"), ("abc", "a whole number"),
                      ("0", "at least 1")):
        with pytest.raises(SystemExit) as e:
            ap.parse_args(["--timesteps", text])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err.startswith("p: error: argument --timesteps: ") and why in err, err
        assert repr(text) in err


def test_check_out_dir_creates_the_folder_and_leaves_nothing_in_it(tmp_path):
    out = tmp_path / "a" / "b"
    assert check_out_dir(out, "--out") == out
    assert out.is_dir() and list(out.iterdir()) == []
    assert check_out_dir(str(out), "--out") == out  # an existing folder is fine


def test_check_out_dir_refuses_a_file_a_path_under_a_file_and_an_unwritable_place(tmp_path):
    f = tmp_path / "notes.md"
    f.write_text("x")
    with pytest.raises(ValueError, match=r"^--out: .*notes\.md is a file, not a folder$"):
        check_out_dir(f, "--out")
    for bad in (f / "sub", "/proc/nope", "/proc/self/nope/deeper"):
        with pytest.raises(ValueError, match=r"^--out: cannot create or write the folder "):
            check_out_dir(bad, "--out")
    assert f.read_text() == "x"


def test_check_finite_still_names_the_argument():
    with pytest.raises(ValueError, match="^dt must be finite"):
        check_finite(math.nan, "dt")


def test_check_finite_bounds_are_inclusive_unless_lo_is_open():
    assert check_finite(0.0, "dt", lo=0.0) == 0.0 and check_finite(1.0, "dt", hi=1.0) == 1.0
    assert check_finite(math.inf, "bound", lo=0.0, lo_open=True, allow_inf=True) == math.inf
    for call, match in ((lambda: check_finite(0.0, "dt", lo=0.0, lo_open=True), "^dt must be > 0"),
                        (lambda: check_finite(-1e-300, "dt", lo=0.0), "^dt must be ≥ 0"),
                        (lambda: check_finite(1.5, "dt", hi=1.0), "^dt must be ≤ 1"),
                        (lambda: check_finite(math.inf, "dt", hi=1.0), "^dt must be finite")):
        with pytest.raises(ValueError, match=match):
            call()


def test_check_choice_returns_the_option_and_lists_the_options():
    got = check_choice(np.str_("linear"), "dynamics", ("linear", "nonlinear"))
    assert got == "linear" and type(got) is str  # the option itself, not NumPy's string
    for bad in ("Linear", None, np.array(["linear", "linear"]), ["linear"]):
        with pytest.raises(ValueError, match=r"^dynamics must be one of \('linear', 'nonlinear'\)"):
            check_choice(bad, "dynamics", ("linear", "nonlinear"))


@pytest.mark.parametrize("call", [lambda: check_int(1.5, "n_steps", 1),
                                  lambda: check_int(0, "n_steps", 1),
                                  lambda: check_finite(float("nan"), "n_steps"),
                                  lambda: check_finite(3.0, "n_steps", hi=2.0),
                                  lambda: check_choice("x", "n_steps", ("a",))])
def test_a_bad_value_is_a_field_error_that_names_its_field(call):
    """Callers say which flag or key to fix from ``field``, not from the message."""
    from eelenv.validation import FieldError

    with pytest.raises(FieldError) as err:
        call()
    assert err.value.field == "n_steps" and isinstance(err.value, ValueError)


def test_a_train_config_error_names_its_field():
    from eelenv.training.config import TrainConfig
    from eelenv.validation import FieldError

    for field, value in (("timesteps", 0), ("seed", -1), ("threads", 0), ("algo", "dqn")):
        with pytest.raises(FieldError) as err:
            TrainConfig(**{"algo": "ppo", field: value})
        assert err.value.field == field
