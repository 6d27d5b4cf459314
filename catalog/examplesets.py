"""Example sets: a recipe's A and A' clips paired by their tags, the clips left unpaired, the
targets that already have a captured counterpart, and each pair's weight for one target.

A recipe's ``[examples]`` selects A clips and A' clips by tag (``a``, ``a_prime``, less
``exclude``) and pairs them by ``pair_by``: one tag key or several. An A and an A' pair when
they agree on every key (``pair_by = ["content", "take"]`` with ``a = ["style:normal"]`` and
``a_prime = ["style:elderly"]``: every kind of motion the catalog holds in both styles, take by
take). A clip without a tag of one of the keys agrees with another clip without it: so a
catalog whose clips carry no ``take`` tag still pairs its single A with its single A', as
``pair_by = "take"`` (the default) always did.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from .describe import captured_name

Key = tuple[str | None, ...]


@dataclass(frozen=True)
class Unpaired:
    """An example clip that found no partner: its index row, which side it was selected for
    ("a" or "a_prime") and why, in a few words."""

    row: dict
    side: str
    why: str

    def to_dict(self) -> dict:
        return {"clip_id": self.row["clip_id"], "name": clip_name(self.row), "side": self.side, "why": self.why}


def clip_name(row: dict) -> str:
    """A clip's readable name: its row's own, else the stem of the file it was ingested from,
    else its clip id."""
    if row.get("name"):
        return str(row["name"])
    return captured_name(row["source"]) if row.get("source") else str(row["clip_id"])


def key_of(row: dict, keys: Sequence[str]) -> Key:
    """The values of a clip's tags of ``keys``, in order (None for a key it has no tag of; the
    first, for a key it has several of)."""
    out = []
    for k in keys:
        prefix = k + ":"
        out.append(next((t[len(prefix) :] for t in row["tags"] if t.startswith(prefix)), None))
    return tuple(out)


def _shown(key: Key, keys: Sequence[str]) -> str:
    return ", ".join(f"{k}:{v}" if v is not None else f"no {k}" for k, v in zip(keys, key, strict=True))


def _first(row: dict) -> tuple:
    """Earlier ingested first, then by clip id (a row without the time: after those with it)."""
    t = row.get("ingested_at")
    return (t is None, t.timestamp() if t is not None else 0.0, row["clip_id"])


def pair_rows(
    rows_a: list[dict], rows_ap: list[dict], keys: Sequence[str]
) -> tuple[list[tuple[dict, dict]], list[Unpaired]]:
    """Pair A rows with the A' row that agrees with each on every key of ``keys``.

    Returns the pairs, ordered by their key's values (a pair's position is its number in the
    derivation key, provenance and reports: for one key this is the order recipes always had),
    and the clips left unpaired: an A with no such A', an A' with no such A, and an A' with the
    same values as an earlier one. Earlier is earlier ingested (then by clip id), whatever the
    order of the index's parts: each A takes the first A' of its values, so a clip ingested
    later does not change the pairs, or the keys of what they made.
    """
    by_key: dict[Key, dict] = {}
    unpaired = []
    for r in sorted(rows_ap, key=_first):
        k = key_of(r, keys)
        if k in by_key:
            why = f"another A' ({clip_name(by_key[k])}) has the same {_shown(k, keys)}"
            unpaired.append(Unpaired(r, "a_prime", why))
        else:
            by_key[k] = r
    keyed = sorted(((key_of(r, keys), r) for r in sorted(rows_a, key=_first)), key=lambda kr: tuple(map(str, kr[0])))
    pairs, used = [], set()
    for k, r in keyed:
        if k in by_key:
            pairs.append((r, by_key[k]))
            used.add(k)
        else:
            unpaired.append(Unpaired(r, "a", f"no A' with {_shown(k, keys)}"))
    unpaired += [Unpaired(r, "a_prime", f"no A with {_shown(k, keys)}") for k, r in by_key.items() if k not in used]
    return pairs, unpaired


def counterparts(targets: list[dict], pairs: Sequence[tuple[dict, dict]]) -> tuple[list[dict], list[tuple[dict, dict]]]:
    """Split the targets into those to enrich and those that are an example A themselves, each
    with its A': its captured counterpart. A curator wants the clips that have none; the others
    are reported with it (``RunSummary``), not enriched."""
    own = {a["clip_id"]: ap for a, ap in pairs}
    todo = [t for t in targets if t["clip_id"] not in own]
    have = [(t, own[t["clip_id"]]) for t in targets if t["clip_id"] in own]
    return todo, have


def pair_weights(diagnostics: dict, n_pairs: int) -> list[float] | None:
    """How much each of the ``n_pairs`` example pairs counted for one target, summing to 1 over
    the pairs the fit used (0.0 for a pair left out): the engine's ``pair_weights`` when its
    diagnostics hold them (one per pair, in order), else equal weights over the pairs it kept
    (all but ``excluded_pairs``). None when there are no pairs, or the engine kept none."""
    given = diagnostics.get("pair_weights")
    if isinstance(given, list) and len(given) == n_pairs and all(isinstance(w, int | float) for w in given):
        return [float(w) for w in given]
    left_out = set(diagnostics.get("excluded_pairs") or [])
    kept = [k for k in range(n_pairs) if k not in left_out]
    if not kept:
        return None
    return [1.0 / len(kept) if k not in left_out else 0.0 for k in range(n_pairs)]


def weighted_pairs(pairs: Sequence[dict], weights: Sequence[float] | None) -> list[dict]:
    """``pairs`` (dicts with ``pair``, the pair's number) with a ``weight`` each, heaviest
    first (ties in pair order); unchanged order and no weights when ``weights`` is None."""
    if weights is None:
        return [dict(p) for p in pairs]
    out = [{**p, "weight": float(weights[p["pair"]])} for p in pairs if 0 <= p["pair"] < len(weights)]
    return sorted(out, key=lambda p: (-p["weight"], p["pair"]))


def short_labels(names: Sequence[str]) -> list[str]:
    """What tells each name from the others: the ``_``-separated words all of them begin and
    end with left out (``dataset-2_walk_normal_001``, ``dataset-2_run_normal_001`` → ``walk``,
    ``run``); a name left with nothing (all alike) stays whole."""
    words = [n.split("_") for n in names]
    if len(words) < 2:
        return list(names)
    shortest = min(len(w) for w in words)
    head = next((i for i in range(shortest) if len({w[i] for w in words}) > 1), shortest)
    tail = next((i for i in range(shortest - head) if len({w[-1 - i] for w in words}) > 1), shortest - head)
    out = ["_".join(w[head : len(w) - tail]) for w in words]
    return [o or n for o, n in zip(out, names, strict=True)]


def weights_text(pairs: Sequence[dict], limit: int | None = None, label: str | None = None) -> str:
    """Weighted pairs (``weighted_pairs``) as one line, heaviest first:
    ``walk_normal_001 : walk_elderly_001 0.42, …``, or with ``label`` (a key of each pair, such
    as ``"label"``) by that name alone (``walk 0.42, …``); pairs of weight 0 (left out) last,
    said so."""
    used = [p for p in pairs if p.get("weight", 0.0) > 0.0]
    shown = used if limit is None else used[:limit]
    text = ", ".join(
        f"{p[label] if label else p['a_name'] + ' : ' + p['a_prime_name']} {p['weight']:.2f}" for p in shown
    )
    if limit is not None and len(used) > limit:
        text += f", {len(used) - limit} more"
    left = len(pairs) - len(used)
    return text + (f" ({left} left out)" if left else "")
