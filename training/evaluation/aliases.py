"""``swarm-env evaluate --policies``: short names (``NAME=SPEC``), training seeds of one method,
and short unique labels for the plots.

A policy argument is a spec (``rules``, ``model:PATH`` ...: ``training.evaluation.specs``) or
``NAME=SPEC``, which names it ``NAME`` in every table, file and plot. The same ``NAME`` given
for several model specs means "training seeds of one method"::

    --policies attn=model:runs/attn_s0 attn=model:runs/attn_s1 attn=model:runs/attn_s2 rules

evaluates each run (``attn[s0]``, ``attn[s1]`` ...: the method's name and the run folder's
name less the prefix the runs share) and reports the method as the IQM across its runs.

An argument is read as ``NAME=SPEC`` when the text before its first ``=`` is a name
(letters, digits and ``_ . + -``, starting with a letter, digit or ``_``); a model path
with such a prefix (``lr=1e-4.zip``) is written ``model:./lr=1e-4.zip``.

An unaliased model spec keeps its spec as its name (in the tables and files); its plot label
is the run folder's name, or as many trailing path parts as make it unique.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from swarm_env.clitools import CommandError
from training.evaluation.specs import (
    BUILTIN_POLICIES,
    MODEL_PREFIX,
    policy_from_spec,
    resolve_model_path,
)
from training.runs.folder import MODEL_FILE

NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*")


@dataclass(frozen=True)
class PolicyArg:
    """One evaluated policy, as ``--policies`` named it.

    Attributes:
        name: its unique name in the results (the alias, ``METHOD[run]`` for a training seed
            of a method, or the spec itself).
        spec: the spec ``training.evaluation.specs.policy_from_spec`` takes.
        label: its short label in the plots (unique).
        method: the method it is a training seed of, or None.
    """

    name: str
    spec: str
    label: str
    method: str | None = None


@dataclass(frozen=True)
class PolicyPlan:
    """What ``--policies`` asks for: the policies in order, the methods (name -> the names
    of its training seeds, in order) and the plot label of each policy and method."""

    policies: list[PolicyArg]
    methods: dict[str, list[str]]
    labels: dict[str, str]


def split_alias(text: str) -> tuple[str | None, str]:
    """``"NAME=SPEC"`` -> ``(NAME, SPEC)``; a plain spec -> ``(None, spec)``.

    Raises ``CommandError`` for an empty name or spec (``=rules``, ``attn=``)."""
    head, sep, tail = text.partition("=")
    if not sep:
        return None, text
    if head == "":
        raise CommandError(f"--policies {text!r}: the name before '=' is empty")
    if NAME.fullmatch(head) is None:
        return None, text  # a path holding '=' (e.g. runs/lr=1e-4/model.zip)
    if tail == "":
        raise CommandError(f"--policies {text!r}: nothing after '{head}='")
    return head, tail


def _is_model(spec: str) -> bool:
    """A model spec (``model:PATH`` or ``PATH.zip``), the other kind than a built-in name."""
    return spec.startswith(MODEL_PREFIX) or spec.endswith(".zip")


def _label_path(spec: str) -> Path:
    """The path a model's label is made from: its run folder (for ``RUN/model.zip``), else
    the file without ``.zip``. The spec must resolve (``FileNotFoundError`` otherwise)."""
    path = resolve_model_path(spec).absolute()
    return path.parent if path.name == MODEL_FILE else path.with_suffix("")


def short_labels(paths: Sequence[Path], taken: Sequence[str] = ()) -> list[str]:
    """For each path, its last part, or as many trailing parts (joined by ``/``) as make it
    unique among ``paths`` and not one of ``taken``; the whole path if nothing shorter is."""
    parts = [p.parts for p in paths]
    depth = [1] * len(paths)
    while True:
        labels = ["/".join(p[-d:]) for p, d in zip(parts, depth)]
        clash = [
            i
            for i, lab in enumerate(labels)
            if (labels.count(lab) > 1 or lab in taken) and depth[i] < len(parts[i])
        ]
        if not clash:
            return labels
        for i in clash:
            depth[i] += 1


def seed_labels(labels: Sequence[str]) -> list[str]:
    """The run labels of one method's training seeds without the prefix they share, cut at a
    separator (``_ - . /``): ``attn_s0, attn_s1`` -> ``s0, s1``; as given when nothing is
    shared or a label would be left empty."""
    if len(labels) < 2:
        return list(labels)
    prefix = labels[0]
    for lab in labels[1:]:
        while not lab.startswith(prefix):
            prefix = prefix[:-1]
    cut = max(prefix.rfind(c) for c in "_-./") + 1
    if cut == 0 or any(len(lab) == cut for lab in labels):
        return list(labels)
    return [lab[cut:] for lab in labels]


def plan_policies(args: Sequence[str]) -> PolicyPlan:
    """Read ``--policies``; ``CommandError`` (one line) for a name given to two different
    things, a name shared by a built-in policy, or a model given twice to one method.
    Model specs are resolved here, so a missing file is ``FileNotFoundError``."""
    split = [split_alias(a) for a in args]
    for _, spec in split:
        if spec not in BUILTIN_POLICIES and not _is_model(spec):
            policy_from_spec(spec)  # raises its error: an unknown policy
    groups: dict[str, list[str]] = {}
    for alias, spec in split:
        if alias is not None:
            groups.setdefault(alias, []).append(spec)
    for alias, specs in groups.items():
        if len(specs) > 1:
            builtin = [s for s in specs if not _is_model(s)]
            if builtin:
                raise CommandError(
                    f"--policies: {alias!r} is given to {len(specs)} policies, one of them "
                    f"{builtin[0]!r}; only model specs (training seeds of one method) can "
                    "share a name"
                )
    plain = [spec for alias, spec in split if alias is None]
    for name in plain:
        if name in groups:
            raise CommandError(f"--policies: the name {name!r} is given twice")
    # Plot labels of the unaliased models: short, unique, not a name used otherwise.
    plain_models = [s for s in plain if _is_model(s)]
    taken = [*groups, *(s for s in plain if not _is_model(s))]
    auto = dict(zip(plain_models, short_labels([_label_path(s) for s in plain_models], taken)))

    policies: list[PolicyArg] = []
    methods: dict[str, list[str]] = {}
    labels: dict[str, str] = {}
    for alias, spec in split:
        if alias is None:
            policies.append(PolicyArg(spec, spec, auto.get(spec, spec)))
            labels[spec] = auto.get(spec, spec)
        elif len(groups[alias]) == 1:
            policies.append(PolicyArg(alias, spec, alias))
            labels[alias] = alias
        elif alias not in methods:
            specs = groups[alias]
            paths = [_label_path(s) for s in specs]
            for i, p in enumerate(paths):
                if p in paths[:i]:
                    raise CommandError(
                        f"--policies: {alias}={specs[i]} is the model of {alias}="
                        f"{specs[paths.index(p)]} again (a training seed would weigh twice)"
                    )
            runs = seed_labels(short_labels(paths))
            methods[alias] = []
            labels[alias] = alias
            for s, run in zip(specs, runs):
                name = f"{alias}[{run}]"
                policies.append(PolicyArg(name, s, name, alias))
                methods[alias].append(name)
                labels[name] = name
    return PolicyPlan(policies, methods, labels)
