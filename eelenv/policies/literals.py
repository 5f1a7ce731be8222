"""The restricted literals of a policy's hyperparameters (RL-Zoo ``policy_kwargs``,
``normalize``): :func:`parse_literal` is their one parser, used by the model loader
and by :mod:`eelenv.training.config`, and :func:`check_policy_kwargs` bounds the
networks they may ask for."""

from __future__ import annotations

import ast
from collections.abc import Mapping
from typing import Any

#: ``nn.<name>`` activations a ``policy_kwargs`` literal may name (``activation_fn``).
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus",
               "Identity")


_MAX_LITERAL = 10_000  # characters: a hyperparameter literal is a line, not a program


#: The largest hidden layer a policy file or a hyperparameter file may ask for (units;
#: also an LSTM's hidden size and TQC's quantiles), and the most hidden layers (also
#: LSTM layers and critics). The project's networks have at most 256 units and three
#: layers; these bounds keep a crafted ``net_arch`` (``[200000, 200000]``: 160 GB) from
#: being allocated before anything else is checked.
MAX_LAYER_UNITS = 4096
MAX_LAYERS = 16


def _check_layers(value: Any, name: str) -> None:
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{name}: a list of layer sizes, got {value!r}")
    if len(value) > MAX_LAYERS:
        raise ValueError(f"{name}: at most {MAX_LAYERS} hidden layers, got {len(value)}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_LAYER_UNITS:
            raise ValueError(f"{name}: each layer has 1 to at most {MAX_LAYER_UNITS} units "
                             f"(a whole number), got {v!r}")


def check_policy_kwargs(pk: Mapping[str, Any], name: str = "policy_kwargs") -> None:
    """The sizes in a policy's ``policy_kwargs`` are bounded: ``net_arch`` a list of
    layer sizes or a mapping ``pi``/``vf``/``qf`` of such lists, each layer 1 to
    :data:`MAX_LAYER_UNITS` units and at most :data:`MAX_LAYERS` layers;
    ``lstm_hidden_size`` and ``n_quantiles`` at most :data:`MAX_LAYER_UNITS`,
    ``n_lstm_layers`` and ``n_critics`` at most :data:`MAX_LAYERS` (all at least 1).
    ``ValueError`` naming ``name.<key>`` otherwise."""
    from ..validation import check_int

    if not isinstance(pk, Mapping):
        raise ValueError(f"{name}: a mapping, got {pk!r}")
    arch = pk.get("net_arch")
    if isinstance(arch, Mapping):
        for k, v in arch.items():
            if k not in ("pi", "vf", "qf"):
                raise ValueError(f"{name}.net_arch: keys are 'pi', 'vf' and 'qf', got {k!r}")
            _check_layers(v, f"{name}.net_arch.{k}")
    elif arch is not None:
        _check_layers(arch, f"{name}.net_arch")
    for key, hi in (("lstm_hidden_size", MAX_LAYER_UNITS), ("n_quantiles", MAX_LAYER_UNITS),
                    ("n_lstm_layers", MAX_LAYERS), ("n_critics", MAX_LAYERS)):
        if key in pk:
            v = pk[key]
            if isinstance(v, float):  # an int in a model file; 2.0 is not a size
                raise ValueError(f"{name}.{key} must be a whole number, got {v!r}")
            check_int(v, f"{name}.{key}", 1, hi)


def parse_literal(text: str, key: str) -> Any:
    """The value of the literal ``text`` (the value of configuration key ``key``).

    Nothing is evaluated: the text is parsed by :func:`ast.parse` and its tree read
    node by node. The grammar: numbers (with a sign), strings, booleans, ``None``,
    lists, tuples, ``{"k": v}`` with string keys, ``dict(k=v, ...)``, and
    ``nn.<activation>`` (one of :data:`ACTIVATIONS`, returned as the ``torch.nn``
    class) as the value of an ``activation_fn`` entry only.

    Raises
    ------
    ValueError
        Naming ``key`` and the first construct outside the grammar (a call, a name,
        an attribute, an operator, a comprehension, ...).
    """
    if not isinstance(text, str) or len(text) > _MAX_LITERAL:
        raise ValueError(f"{key} must be a literal string of at most {_MAX_LITERAL} "
                         f"characters, got {str(text)[:80]!r}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as e:
        raise ValueError(f"{key}: {text[:80]!r} is not a literal ({type(e).__name__})"
                         ) from None
    try:
        return _node_value(tree.body, key, activation=False)
    except RecursionError:
        raise ValueError(f"{key}: {text[:80]!r} is nested too deeply") from None


def _node_value(node: ast.AST, key: str, *, activation: bool) -> Any:
    if isinstance(node, ast.Constant) and (node.value is None or isinstance(
            node.value, (bool, int, float, str))):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)) \
            and isinstance(node.operand, ast.Constant) \
            and type(node.operand.value) in (int, float):
        v = node.operand.value
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.List):
        return [_node_value(e, key, activation=False) for e in node.elts]
    if isinstance(node, ast.Tuple):
        return tuple(_node_value(e, key, activation=False) for e in node.elts)
    if isinstance(node, ast.Dict):
        out: dict[str, Any] = {}
        for k, v in zip(node.keys, node.values):
            if not (isinstance(k, ast.Constant) and isinstance(k.value, str)):
                raise ValueError(f"{key}: dict keys must be strings, got "
                                 f"{ast.unparse(k) if k is not None else '**'}")
            out[k.value] = _node_value(v, key, activation=k.value == "activation_fn")
        return out
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
            and node.func.id == "dict" and not node.args \
            and all(kw.arg is not None for kw in node.keywords):
        return {kw.arg: _node_value(kw.value, key, activation=kw.arg == "activation_fn")
                for kw in node.keywords}
    if activation and isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
            and node.value.id == "nn" and node.attr in ACTIVATIONS:
        import torch.nn as nn

        return getattr(nn, node.attr)
    raise ValueError(
        f"{key}: {ast.unparse(node)[:80]!r} is not allowed (nothing is evaluated: only "
        f"numbers, strings, booleans, None, lists, dict(...) and, for activation_fn, "
        f"nn.<{'|'.join(ACTIVATIONS)}>)")
