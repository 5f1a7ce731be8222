"""Trained policies as controllers: load a model file, apply its observation normalisation.

A model is an SB3 ``.zip`` with a sidecar ``<stem>.sidecar.npz`` beside it holding
the algorithm name, the ``VecNormalize`` observation statistics (mean, var, epsilon,
clip) and the SHA-256 of the zip — a checked ``.npz`` of plain arrays, no pickle (not
a file of SB3's ``VecNormalize.save``, which pickles; it was named
``<stem>.vecnormalize.npz`` before, which is still read when the new name is absent).
:func:`load_policy` returns an object with SB3's ``predict`` that normalises raw
env observations exactly as training did, so ``baselines.scoring.evaluate`` can
score it like any controller.

Loading never unpickles (:func:`load_model`): SB3's zip stores the entries of its
``data`` JSON that are not JSON (spaces, schedules, the policy class, buffers) as
cloudpickle, which runs code when read. Every such entry is rebuilt here from its
readable part or from what the caller knows and handed to SB3 as ``custom_objects``,
so SB3 never reads the pickle; an entry this module does not know is refused. The
network weights are read by ``torch.load(weights_only=True)`` (SB3's own call).
:func:`parse_literal` is the one parser of the restricted literals (RL-Zoo
``policy_kwargs``, ``normalize``) used here and by :mod:`eelenv.training.config`.

The package's modules, by job: :mod:`~eelenv.policies.literals` (the hyperparameter
literals), :mod:`~eelenv.policies.loading` (zips without unpickling),
:mod:`~eelenv.policies.files` (sidecars, :func:`load_policy`, the shipped policies),
:mod:`~eelenv.policies.folding` (normalisation folded into the weights) and
:mod:`~eelenv.policies.bc` (the NumPy behaviour-cloned policy). Everything public is
importable from ``eelenv.policies``.
"""

from .bc import BCPolicy
from .files import (
    LEGACY_SIDECAR_SUFFIX,
    SHIPPED_SUFFIX,
    SIDECAR_SUFFIX,
    NormalizedPolicy,
    existing_sidecar,
    export_policy,
    load_policy,
    shipped_algo,
    shipped_clone_path,
    shipped_model,
    shipped_model_path,
    shipped_policy,
    shipped_policy_path,
    sidecar_path,
)
from .folding import fold_normalization, fold_policy_file, input_layers, replace_policy_state
from .literals import ACTIVATIONS, MAX_LAYER_UNITS, MAX_LAYERS, check_policy_kwargs, parse_literal
from .loading import ALGOS, RECURRENT, algo_class, default_policy, load_model

__all__ = ["ACTIVATIONS", "ALGOS", "BCPolicy", "MAX_LAYERS", "MAX_LAYER_UNITS",
           "NormalizedPolicy", "RECURRENT", "algo_class", "check_policy_kwargs",
           "default_policy", "export_policy", "fold_normalization", "fold_policy_file",
           "input_layers", "load_model", "load_policy", "parse_literal",
           "replace_policy_state", "shipped_algo", "shipped_clone_path", "shipped_model",
           "shipped_model_path",
           "shipped_policy", "shipped_policy_path", "sidecar_path", "SHIPPED_SUFFIX",
           "existing_sidecar", "SIDECAR_SUFFIX", "LEGACY_SIDECAR_SUFFIX"]
