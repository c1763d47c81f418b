"""The first `decide_batch` (before issue 17's rewrite), kept as a reference: the same draws from
the same seed, so the fast version must give exactly the same arrays, row for row.

It gathers per-pair info words and per-(pair, swap) outcome words like the fast version, but
with boolean masks and whole-row passes, the way it was first written and tested.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldlang.runtime.shield import (
    EXPLAIN_BLOCKED,
    EXPLAIN_PREFERRED,
    EXPLAIN_UNSAFE,
    KEPT,
    NO_EXPLANATION,
    NO_SAFE_ACTION,
    PREFERRED,
    UNSAFE,
    Shield,
)

_OUTCOME = np.dtype([("kind", "i1"), ("explanation", "i1"), ("rule", "<i2")])


def _tables(shield: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    safe = shield._safe_np
    preferred = shield._preferred_np
    n_states, n_actions = safe.shape
    n_safe = safe.sum(axis=1).astype(np.int32)
    order = np.argsort(~safe, axis=1, kind="stable")
    a = np.arange(n_actions)[None, :]
    ok = safe
    some = np.broadcast_to(np.asarray(safe.any(axis=1))[:, None], safe.shape)
    p = np.broadcast_to(preferred[:, None], safe.shape)
    p_safe = (p >= 0) & np.take_along_axis(safe, np.maximum(p, 0), axis=1)
    info = ok.astype(np.int32) | (some.astype(np.int32) << 1) | (p_safe.astype(np.int32) << 2)
    info |= (p.astype(np.int32) + 1) << 8
    kind0 = np.where(ok, KEPT, np.where(some, UNSAFE, NO_SAFE_ACTION))
    blocked = (p >= 0) & ~p_safe & (p != a)
    expl0 = np.where(~ok & some, EXPLAIN_UNSAFE, np.where(blocked, EXPLAIN_BLOCKED, NO_EXPLANATION))
    rule0 = np.where(ok, -1, shield._violation_np)
    kind1 = np.where(ok, PREFERRED, UNSAFE)
    expl1 = np.where(ok, EXPLAIN_PREFERRED, EXPLAIN_UNSAFE)
    if not shield.explanations:
        expl0 = np.zeros_like(expl0)
        expl1 = np.zeros_like(expl1)
    outcome = np.empty((n_states, n_actions, 2), dtype=_OUTCOME)
    outcome["kind"] = np.stack([kind0, kind1], axis=-1)
    outcome["explanation"] = np.stack([expl0, expl1], axis=-1)
    outcome["rule"] = np.stack([rule0, rule0], axis=-1).astype(np.int32) + 2
    return info.astype(np.int32).ravel(), outcome.ravel().view(np.int32), n_safe, order.astype(np.int32).ravel()


def reference_decide_batch(shield: Shield, states: np.ndarray, proposed: np.ndarray, q: np.ndarray | None) -> dict[str, np.ndarray]:
    """The arrays of `shield.decide_batch(states, proposed, q)`, drawing from `shield`'s generator."""
    pair_info, outcomes, n_safe, kth_safe = _tables(shield)
    s = np.asarray(states, dtype=np.int64)
    a = np.asarray(proposed, dtype=np.int64)
    n, n_actions = s.shape[0], shield.n_actions
    pair = (s * n_actions + a).astype(np.int32)
    info = pair_info.take(pair)
    action0 = a.astype(np.int32)
    rows = np.flatnonzero((info & 3) == 2)
    if rows.size:
        pick = shield._rng.random(rows.size)
        pick *= n_safe.take(s[rows])
        action0[rows] = kth_safe.take(pair[rows] - action0[rows] + pick.astype(np.int32))
    pair = pair * 2
    if q is None:
        p = np.full(n, -1, dtype=np.int32)
    else:
        p = (info >> 8) - 1
        rows_all = np.arange(n)
        q_p = q[rows_all, np.maximum(p, 0)]
        q_a = q[rows_all, action0]
        p_safe = (info >> 2) & 1
        swap = (q_p >= q_a) & (p_safe == 1) & (p != action0)
        pair = pair + swap
        action0 = np.where(swap, p, action0)
    out = outcomes.take(pair).view(_OUTCOME)
    kind = np.ascontiguousarray(out["kind"])
    explanation = np.ascontiguousarray(out["explanation"])
    rule = np.ascontiguousarray(out["rule"]) - 2
    if q is None:
        explanation = explanation * (explanation != EXPLAIN_BLOCKED)
    else:
        rule = np.where(kind == PREFERRED, shield._preference_rule_np.take(s), rule)
    return {"action": action0, "kind": kind, "rule": rule, "preferred": p, "explanation": explanation}
