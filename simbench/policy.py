"""The policy API: a small protocol, and a registry filled from entry points, ``module:Class`` and ``path/file.py:Class``.

A policy plans from an :class:`~simbench.scene.observation.Observation` and returns a
:class:`~simbench.trajectory.Trajectory` (rear axle, ego frame at t0, by default 8 poses at 0.5 s).
A policy may declare its settings as a frozen dataclass on the class attribute ``Options`` (fields of
int, float, str, bool or Optional of those, each with a default); its constructor then takes
``options: Options | None = None``, and ``simbench run|eval --policy-option KEY=VALUE`` sets them.
See ``docs/policy-api.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import math
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Protocol, runtime_checkable

from simbench.scene.observation import Observation
from simbench.trajectory import Trajectory

ENTRY_POINT_GROUP = "simbench.policies"


@dataclass(frozen=True, slots=True)
class ScenarioInfo:
    """What a policy is told at the start of an episode."""

    scenario_id: str
    family: str
    seed: int
    replan_interval: float  # [s]
    policy_seed: int = 0  # for stochastic policies (``simbench run --seed``)


@runtime_checkable
class Policy(Protocol):
    """``name`` and ``version`` identify results; ``reset`` starts an episode; ``plan`` answers one observation."""

    name: str
    version: str

    def reset(self, scenario: ScenarioInfo) -> None: ...

    def plan(self, observation: Observation) -> Trajectory: ...


def plan_batch(policy: Policy, observations: list[Observation]) -> list[Trajectory]:
    """The policy's own ``plan_batch`` when it has one (a learned model batches on its device), else ``plan`` in turn."""
    batched = getattr(policy, "plan_batch", None)
    return list(batched(observations)) if batched is not None else [policy.plan(o) for o in observations]


def drives_in_sumo(policy: Policy) -> bool:
    """True for policies that let SUMO's own driver model drive the ego (the ``expert``)."""
    return bool(getattr(policy, "drives_in_sumo", False))


def _check(cls, where: str):
    missing = [m for m in ("reset", "plan") if not callable(getattr(cls, m, None))]
    missing += [a for a in ("name", "version") if not isinstance(getattr(cls, a, None), str)]
    if missing:
        raise TypeError(f"{where}: not a simbench policy, missing {', '.join(missing)} (see docs/policy-api.md)")
    return cls


def registered() -> dict[str, object]:
    """Entry points of the ``simbench.policies`` group, by name (not loaded)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def load_policy(name: str):
    """The policy class for a registered ``name``, a ``module:Class`` path (the module importable, e.g. on
    PYTHONPATH) or a ``path/to/file.py:Class`` file; unknown names list the known ones."""
    if ":" in name:
        module, _, attr = name.rpartition(":")
        where = f"policy {name!r}"
        if module.endswith(".py"):
            loaded = _import_file(Path(module), where)
        else:
            try:
                loaded = importlib.import_module(module)
            except ModuleNotFoundError as e:
                own = e.name is not None and (module + ".").startswith(e.name + ".")  # not a module that it imports
                hint = "; put its folder on PYTHONPATH, or give the file as path/to/file.py:Class" if own else ""
                raise ValueError(f"{where}: cannot import module {module!r} ({e}){hint}") from None
            except Exception as e:
                raise ValueError(f"{where}: cannot import module {module!r} ({type(e).__name__}: {e})") from None
        if not hasattr(loaded, attr):
            raise ValueError(f"{where}: cannot import: module {module!r} has no attribute {attr!r}")
        return _check(getattr(loaded, attr), where)
    known = registered()
    if name not in known:
        listed = ", ".join(sorted(known)) or "none"
        raise ValueError(f"unknown policy {name!r}; known: {listed} (or give module:Class or path/to/file.py:Class)")
    return _check(known[name].load(), f"policy {name!r}")


def _import_file(path: Path, where: str):
    """Import a policy file once per process under a name of its own (worker processes import it again, by path)."""
    if not path.is_file():
        raise ValueError(f"{where}: cannot import: no such file {str(path)!r}")
    resolved = path.resolve()
    module_name = f"simbench_policy_file_{resolved.stem}_{hashlib.sha256(str(resolved).encode()).hexdigest()[:8]}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, resolved)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # dataclasses and pickling look classes up by their module's name
    try:
        spec.loader.exec_module(module)
    except Exception as e:
        del sys.modules[module_name]
        raise ValueError(f"{where}: cannot import {str(path)!r} ({type(e).__name__}: {e})") from None
    return module


def make_policy(name: str, options=None, **kwargs) -> Policy:
    """A new policy ``name`` (see :func:`load_policy`). ``options``: its ``Options`` instance, or a mapping of option
    values (:func:`options_to_json`'s form; missing ones keep their defaults), or None for the defaults. Keyword
    arguments named like an option set it (``make_policy("pdm_closed", preset="navsim-v2.2")``); the others go to the
    constructor as they are. A policy that declares no ``Options`` is built from ``kwargs`` alone."""
    cls = load_policy(name)
    options_type = policy_options(cls)
    if options_type is None:
        if options:
            raise PolicyOptionError(f"policy {_policy_name(cls)!r} takes no options; given {options!r}")
        return cls(**kwargs)
    if options is None or isinstance(options, Mapping):
        options = options_from_json(cls, options or {})
    elif not isinstance(options, options_type):
        raise TypeError(f"policy {_policy_name(cls)!r}: options: expected {options_type.__name__}, a mapping or None, "
                        f"got {type(options).__name__}")
    named = {k: kwargs.pop(k) for k in list(kwargs) if k in _option_types(options_type)}
    return cls(options=dataclasses.replace(options, **named) if named else options, **kwargs)


# --- policy options ---------------------------------------------------------------------------------------------

OPTION_TYPES = (bool, int, float, str)  # what an option's field may be, or Optional of one of them
TRUE_WORDS, FALSE_WORDS = ("true", "1", "yes"), ("false", "0", "no")


class PolicyOptionError(ValueError):
    """An option the policy does not declare, a malformed ``KEY=VALUE`` pair, or a value that does not fit its type."""


def policy_options(cls) -> type | None:
    """The policy class's options type (its ``Options`` attribute, a frozen dataclass), or None where it declares none.

    A malformed ``Options`` (not a frozen dataclass type; a field without a default, or of a type other than int,
    float, str, bool or Optional of those) is a TypeError naming the field.
    """
    options_type = getattr(cls, "Options", None)
    if options_type is None:
        return None
    where = f"{getattr(cls, '__name__', cls)}.Options"
    if not (isinstance(options_type, type) and dataclasses.is_dataclass(options_type)):
        raise TypeError(f"{where}: expected a frozen dataclass type, got {options_type!r}")
    if not options_type.__dataclass_params__.frozen:
        raise TypeError(f"{where}: expected a frozen dataclass (@dataclass(frozen=True)), got a mutable one")
    _option_types(options_type)  # checks every field
    return options_type


def parse_policy_options(cls, pairs: Sequence[str]):
    """The policy's ``Options`` from ``KEY=VALUE`` texts (``--policy-option``), each value read as its field's type;
    the options not given keep their defaults. None for a policy that declares no ``Options`` (and is given none).

    bool accepts true/false, 1/0, yes/no (any case); an Optional option accepts ``none`` for None; floats must be
    finite. An unknown key, a key given twice, a pair without ``=`` or an ill-typed value is a
    :class:`PolicyOptionError` that names it and lists the policy's options with their types and defaults.
    """
    if isinstance(pairs, str):
        raise TypeError(f"policy options: expected a sequence of KEY=VALUE texts, got the text {pairs!r}")
    pairs = list(pairs)
    options_type = _declared_or_refused(cls, pairs)
    if options_type is None:
        return None
    kinds = _option_types(options_type)
    values: dict[str, object] = {}
    texts: dict[str, str] = {}
    for pair in pairs:
        key, sep, text = str(pair).partition("=")
        if not sep or not key:
            raise PolicyOptionError(f"policy {_policy_name(cls)!r}: option {pair!r}: expected KEY=VALUE; {_known(options_type)}")
        if key not in kinds:
            raise PolicyOptionError(f"policy {_policy_name(cls)!r}: unknown option {key!r}; {_known(options_type)}")
        if key in texts:
            raise PolicyOptionError(f"policy {_policy_name(cls)!r}: option {key!r} given twice ({texts[key]!r} and {text!r})")
        texts[key] = text
        try:
            values[key] = _from_text(text, *kinds[key])
        except ValueError as e:
            raise PolicyOptionError(f"policy {_policy_name(cls)!r}: option {key}={text!r}: {e}; {_known(options_type)}") from None
    return _build(cls, options_type, values)


def options_to_json(options) -> dict:
    """An ``Options`` instance as a JSON-ready dict of every field (defaults included); ``{}`` for None."""
    if options is None:
        return {}
    if not (dataclasses.is_dataclass(options) and not isinstance(options, type)):
        raise TypeError(f"policy options: expected a dataclass instance or None, got {type(options).__name__}")
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}


def options_from_json(cls, data: Mapping[str, object]):
    """The policy's ``Options`` from :func:`options_to_json`'s dict (missing keys keep their defaults; an int is taken
    for a float); None for a policy that declares none and is given none. Errors as :func:`parse_policy_options`."""
    options_type = _declared_or_refused(cls, [f"{k}={v}" for k, v in data.items()])
    if options_type is None:
        return None
    kinds = _option_types(options_type)
    values = {}
    for key, value in data.items():
        if key not in kinds:
            raise PolicyOptionError(f"policy {_policy_name(cls)!r}: unknown option {key!r}; {_known(options_type)}")
        base, optional = kinds[key]
        if value is None and optional:
            values[key] = None
        elif base is float and type(value) in (int, float) and math.isfinite(value):
            values[key] = float(value)
        elif type(value) is base:
            values[key] = value
        else:
            raise PolicyOptionError(f"policy {_policy_name(cls)!r}: option {key}={value!r}: expected "
                                    f"{_type_name(base, optional)}; {_known(options_type)}")
    return _build(cls, options_type, values)


def option_settings(recorded: object) -> dict:
    """A results folder's recorded ``policy_options`` (:func:`options_to_json`'s dict; absent, i.e. None, in older
    folders) as one setting per option, ``policy option NAME``, for a resume to compare. None values are kept: an
    option set since, or unset, is a difference."""
    return {f"policy option {k}": v for k, v in recorded.items()} if isinstance(recorded, Mapping) else {}


def _declared_or_refused(cls, given: list[str]) -> type | None:
    """The policy's options type; an error where options are given to a policy that takes none."""
    options_type = policy_options(cls)
    if given and (options_type is None or not dataclasses.fields(options_type)):
        raise PolicyOptionError(f"policy {_policy_name(cls)!r} takes no options; given {', '.join(given)}")
    return options_type


def _build(cls, options_type: type, values: dict):
    """``options_type(**values)``; the ValueError of its own checks (``__post_init__``) names the policy."""
    try:
        return options_type(**values)
    except ValueError as e:
        raise PolicyOptionError(f"policy {_policy_name(cls)!r}: {e}; {_known(options_type)}") from None


def _option_types(options_type: type) -> dict[str, tuple[type, bool]]:
    """Each field's ``(base type, optional)``; a TypeError for a field without a default or of another type."""
    hints = typing.get_type_hints(options_type)
    out = {}
    for f in dataclasses.fields(options_type):
        where = f"{options_type.__name__}.{f.name}"
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise TypeError(f"{where}: a policy option needs a default")
        hint = hints[f.name]
        args = typing.get_args(hint)
        optional = typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args
        base = next((a for a in args if a is not type(None)), None) if optional and len(args) == 2 else hint
        if base not in OPTION_TYPES:
            raise TypeError(f"{where}: a policy option is int, float, str, bool or Optional of one, got {hint!r}")
        out[f.name] = (base, optional)
    return out


def _from_text(text: str, base: type, optional: bool):
    """``text`` as a value of ``base`` (or None, as ``none``, where ``optional``); a ValueError says what was expected."""
    if optional and text.lower() == "none":
        return None
    expected = f"expected {_type_name(base, optional)}"
    if base is bool:
        if text.lower() in TRUE_WORDS + FALSE_WORDS:
            return text.lower() in TRUE_WORDS
        raise ValueError(f"{expected} (true/false, 1/0, yes/no)")
    if base is str:
        return text
    try:
        value = base(text)
    except ValueError:
        raise ValueError(expected) from None
    if base is float and not math.isfinite(value):
        raise ValueError(f"{expected}, a finite number")
    return value


def _type_name(base: type, optional: bool) -> str:
    return f"{base.__name__} | None" if optional else base.__name__


def _known(options_type: type) -> str:
    """``its options: steps: int = 10, device: str = 'cpu'`` (the field, its type and its default)."""
    kinds = _option_types(options_type)
    listed = ", ".join(f"{f.name}: {_type_name(*kinds[f.name])} = {_default(f)!r}" for f in dataclasses.fields(options_type))
    return f"its options: {listed}"


def _default(f: dataclasses.Field):
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def _policy_name(cls) -> str:
    name = getattr(cls, "name", None)
    return name if isinstance(name, str) else getattr(cls, "__name__", str(cls))
