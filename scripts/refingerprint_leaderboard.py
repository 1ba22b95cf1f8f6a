"""Re-stamp the leaderboard rows whose only change is the fingerprint's definition.

Issue 23 (class 2) made a checkpoint's fingerprint (``training.leaderboard.
spec_fingerprint``) cover its run's config as well as the model zip, because the config
says how the checkpoint acts (``[residual]``, the algorithm). Rows run before that change
record the zip's digest alone, so they read as stale although the same file ran. This
script gives such a row the new fingerprint only when all of these hold, and refuses
otherwise:

- its recorded fingerprint is the digest the old definition gives the model file now (the
  same bytes ran);
- the run config it now reads does not change how the checkpoint acts: no ``[residual]``
  base and the algorithm PPO (the default, which loaded it then), so the policy the row
  measured is the policy the spec loads today.

Every other field of the row is kept as it is (its metrics and commit). It prints one line
per spec it re-stamped, and exits 1 if a stale row fails a check (nothing is written then).

    python scripts/refingerprint_leaderboard.py            # configs/leaderboard.toml
    python scripts/refingerprint_leaderboard.py --dry-run
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import json
import sys
from pathlib import Path

from training.evaluation.specs import (
    algorithm_name,
    digest_files,
    read_run_config,
    residual_config,
    resolve_model_path,
)
from training.leaderboard import (
    EPISODES_FILE,
    load_plan,
    read_episodes,
    spec_fingerprint,
    stale_episodes,
)
from training.leaderboard.episodes import line_of


def legacy_fingerprint(spec: str) -> str:
    """The fingerprint before issue 23: the model zip and a config beside it, no other."""
    model = resolve_model_path(spec)
    digest = hashlib.sha256()
    digest_files(digest, [("model", model)])
    beside = [model.parent / n for n in ("config.toml", "config.json")]
    digest_files(digest, [(c.name, c) for c in beside if c.is_file()])
    return "sha256:" + digest.hexdigest()


def why_not(spec: str, row: dict) -> str | None:
    """Why the row may not be re-stamped, or None if it may."""
    if row.get("fingerprint") != legacy_fingerprint(spec):
        return "its fingerprint is not the old digest of today's model file"
    config = read_run_config(resolve_model_path(spec))
    residual = residual_config(spec, config)
    if residual.base:
        return f"its run config acts as a residual on {residual.base!r}"
    algo = algorithm_name(config)
    if algo.upper() != "PPO":
        return f"its run config names the algorithm {algo!r}"
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=Path("configs/leaderboard.toml"))
    ap.add_argument("--dry-run", action="store_true")
    args = ap.parse_args()
    plan = load_plan(args.config)
    path = Path(plan.out) / EPISODES_FILE
    episodes = read_episodes(path)
    specs = {s for c in plan.controllers for s in c.specs}
    now = {s: spec_fingerprint(s) for s in specs}
    stale = stale_episodes(episodes, now)
    refused = {episodes[k]["spec"]: why_not(episodes[k]["spec"], episodes[k]) for k in stale}
    bad = {s: w for s, w in refused.items() if w}
    for spec, why in sorted(bad.items()):
        print(f"refused {spec}: {why}", file=sys.stderr)
    if bad:
        return 1
    counts = collections.Counter(episodes[k]["spec"] for k in stale)
    old = {episodes[k]["spec"]: episodes[k]["fingerprint"] for k in stale}
    for spec, n in sorted(counts.items()):
        print(f"{spec}: {n} rows, {old[spec][:19]}… -> {str(now[spec])[:19]}…")
    if args.dry_run or not stale:
        return 0
    lines = path.read_bytes().splitlines(keepends=True)
    out = []
    for line in lines:
        row = json.loads(line)
        if row["key"] in stale:
            row["fingerprint"] = now[row["spec"]]
            line = line_of(row)
        out.append(line)
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(b"".join(out))
    tmp.replace(path)
    print(f"wrote {path}: {len(stale)} rows re-stamped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
