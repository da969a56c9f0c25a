"""Choreography: one move per eight-count by beam search over the move graph (seed §4.2.3, Algorithm 3).

Each partial dance is extended one eight-count at a time by the graph neighbours of its
last move and scored by the profile, repetition and energy terms of the seed's Table 4.1
plus a variety cost (`TERMS`); the B best survive each count. Locked counts keep their
move and the search steers towards them. `choreograph` searches, `score_choreography`
scores a given dance, `alternatives` ranks the moves for one count (docs/design/dance.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from service.motion.move_graph import TIERS, MoveFeatures, MoveGraph, body_distance, space_usage

TERMS = ("profile", "repetition", "energy", "variety", "transition")
DEFAULT_WEIGHTS = {k: 1.0 for k in TERMS}
ORDERS = ("left_to_right", "highlights_first")
HIGHLIGHT_SPACING = 8  # counts per highlight placed first by the highlights-first search
DEFAULT_BEAM_WIDTH = 24  # the narrowest width the recommender benchmark finds within 0.99 of the exact optimum
VARIETY_WINDOW = 4  # counts back a move's last use still costs variety
VARIETY_DECAY = 0.7  # each count further back costs this much of the one after it


@dataclass
class CountChoice:
    """The move of one eight-count and why: score is the sum of the weighted terms."""

    move: int
    score: float
    terms: dict[str, float]

    def to_dict(self) -> dict:
        return {"move": self.move, "score": self.score, "terms": dict(self.terms)}


@dataclass
class Choreography:
    moves: list[int]  # one per eight-count
    choices: list[CountChoice]
    total_score: float

    def to_dict(self) -> dict:
        return {
            "moves": list(self.moves),
            "choices": [c.to_dict() for c in self.choices],
            "total_score": self.total_score,
        }


@dataclass
class _Tables:
    """Everything the scores need, precomputed once per song and vocabulary (weights applied)."""

    profile: np.ndarray  # (P, Q) correlation of each move's profile with each count's melody
    trend: np.ndarray  # (P,) -1 falling, 0 level, +1 rising from the previous count
    echo: np.ndarray  # (P,) the earlier count each count repeats, -1 for none
    opening: np.ndarray  # (Q,) energy term of each move at the first count
    transition: np.ndarray  # (3, Q, Q) energy term of prev -> move, by trend + 1
    tier: np.ndarray  # (P, Q) energy term of each move's tier at each count's loudness (`tier_push`)
    repetition: float  # the repetition bonus
    variety: float  # the cost of dancing the previous move again unasked
    liking: np.ndarray  # (Q, Q) the animator's learned liking of prev -> move, in [-1, 1]
    @property
    def counts(self) -> int:
        return self.profile.shape[0]

    @property
    def moves(self) -> int:
        return self.profile.shape[1]


def echo_counts(count_segment: np.ndarray) -> np.ndarray:
    """(P,) for each count, the count at the same place in the last occurrence of its section.

    An occurrence is a run of counts with one label; place o of a run repeats place
    o (modulo its length) of the previous run with that label. -1 where the section is new.
    """
    seg = np.asarray(count_segment)
    echo = np.full(len(seg), -1, dtype=int)
    last_run: dict[int, tuple[int, int]] = {}
    start = 0
    for end in range(1, len(seg) + 1):
        if end == len(seg) or seg[end] != seg[start]:
            label = int(seg[start])
            if label in last_run:
                s, n = last_run[label]
                echo[start:end] = s + np.arange(end - start) % n
            last_run[label] = (start, end - start)
            start = end
    return echo


def count_profiles(features: list[MoveFeatures], half_beats: int) -> np.ndarray:
    """(Q, K) each move's velocity profile as danced, stretched over a count and averaged into K half-beats.

    A move's profile records its validation run, which starts from rest and spans two
    counts (`ValidityConfig`: four periods of two beats); only the second half, the
    move as a dance plays it, is stretched. The first half's start-up, the same slow
    rise for nearly every move, had made the profile term prefer the two moves whose
    rise came earliest: in five generated songs the salamander danced those two in
    turn for most counts (21 10 21 10 ... for 128 counts of a 4-minute song).
    """
    out = np.empty((len(features), half_beats))
    by_length: dict[int, list[int]] = {}
    for i, f in enumerate(features):
        by_length.setdefault(len(f.velocity_profile) - len(f.velocity_profile) // 2, []).append(i)
    for length, rows in by_length.items():
        per_bin = max(1, -(-length // half_beats))
        fine = np.linspace(0, 1, half_beats * per_bin)
        coarse = np.linspace(0, 1, length)
        interp = np.stack([np.interp(fine, coarse, e) for e in np.eye(length)], axis=1)
        profiles = np.stack([features[i].velocity_profile[-length:] for i in rows])
        out[rows] = (profiles @ interp.T).reshape(len(rows), half_beats, per_bin).mean(axis=2)
    return out


def _standardise(x: np.ndarray) -> np.ndarray:
    centred = x - x.mean(axis=1, keepdims=True)
    std = centred.std(axis=1, keepdims=True)
    return np.divide(centred, std, out=np.zeros_like(centred), where=std > 1e-12)


def _validate(count_melody, count_segment, features, graph: MoveGraph | None) -> tuple[np.ndarray, np.ndarray]:
    melody = np.asarray(count_melody, dtype=float)
    if melody.ndim != 2 or melody.shape[0] == 0 or melody.shape[1] < 2:
        raise ValueError(f"count_melody must be (P, 8) with at least one count, got shape {melody.shape}")
    if not np.isfinite(melody).all():
        raise ValueError("count_melody holds non-finite values")
    segment = np.asarray(count_segment)
    if segment.shape != (melody.shape[0],):
        raise ValueError(f"count_segment must be ({melody.shape[0]},), one label per count, got shape {segment.shape}")
    if segment.dtype.kind not in "iu":
        if segment.dtype.kind != "f" or not np.all(np.isfinite(segment)) or np.any(segment != np.round(segment)):
            raise ValueError("count_segment must hold integer section labels")
        segment = segment.astype(int)
    if len(features) == 0:
        raise ValueError("the move vocabulary is empty")
    scalars = np.array([(f.energy, f.space_area, f.space_volume, f.velocity_profile.sum()) for f in features])
    sizes = np.array([f.velocity_profile.size for f in features])
    bad = ~np.isfinite(scalars).all(axis=1) | (sizes == 0)
    if bad.any():
        raise ValueError(f"move {np.flatnonzero(bad)[0]} has empty or non-finite features")
    if graph is not None and (graph.n != len(features) or len(graph.neighbours) != len(features)):
        raise ValueError(f"the graph has {graph.n} moves but the vocabulary has {len(features)}")
    return melody, segment


def _adjacency(graph: MoveGraph | None, q: int) -> np.ndarray:
    adj = np.eye(q, dtype=bool)
    if graph is not None:
        rows = np.repeat(np.arange(q), [len(nb) for nb in graph.neighbours])
        cols = np.concatenate([np.asarray(nb, dtype=int).ravel() for nb in graph.neighbours])
        if cols.size and (cols.min() < 0 or cols.max() >= q):
            raise ValueError(f"the graph has a neighbour outside the vocabulary of {q} moves")
        adj[rows, cols] = True
    return adj | adj.T


def _check_weights(weights) -> dict[str, float]:
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    if set(w) != set(TERMS):
        raise ValueError(f"weights are keyed by {TERMS}, got {sorted(w)}")
    if not all(np.isfinite(float(v)) for v in w.values()):
        raise ValueError(f"weights must be finite numbers, got {w}")
    return {k: float(v) for k, v in w.items()}


def _check_liking(liking, q: int) -> np.ndarray:
    if liking is None:
        return np.zeros((q, q))
    liking = np.asarray(liking, dtype=float)
    if liking.shape != (q, q) or not np.isfinite(liking).all():
        raise ValueError(f"the transition liking must be a finite ({q}, {q}) table, got shape {liking.shape}")
    return liking


def weighted(raw: _Tables, weights: dict[str, float] | None = None, liking=None) -> _Tables:
    """Unit-weight tables (`score_tables` with no weights) scaled by `weights`, with a learned `liking`.

    Every term is linear in its weight, so one song's tables are built once and each
    animator's weights only scale them; this is what lets a learned weighting be used
    without rebuilding the correlation and transition tables per call.
    """
    w = _check_weights(weights)
    return _Tables(profile=w["profile"] * raw.profile, trend=raw.trend, echo=raw.echo,
                   opening=w["energy"] * raw.opening, transition=w["energy"] * raw.transition,
                   tier=w["energy"] * raw.tier,
                   repetition=w["repetition"] * raw.repetition, variety=w["variety"] * raw.variety,
                   liking=w["transition"] * (raw.liking if liking is None else _check_liking(liking, raw.moves)))


def tier_push(level: np.ndarray, features: list[MoveFeatures]) -> np.ndarray:
    """(P, Q) what dancing each move at each count gains over a calm move: loud - |boldness - loud|.

    loud is the count's melody level, from 0 at the song's quietest count to 1 at its
    loudest; boldness the move's tier, from 0 (calm) to 1 (the liveliest tier in the
    vocabulary). A move whose boldness matches the count's loudness gains most, a move
    bolder than twice the loudness loses: the bold moves go to the loud counts and stay out
    of the quiet ones. The energy term's transitions only compare a move with the one
    before, so without this nothing asked for the bold tier at all. A vocabulary of calm
    moves gets zeros, and its dances do not change.
    """
    rank = np.array([TIERS.index(f.tier) for f in features], dtype=float)
    if rank.max() == 0:
        return np.zeros((len(level), len(features)))
    span = level.max() - level.min()
    loud = (level - level.min()) / span if span > 1e-12 else np.full(len(level), 0.5)
    boldness = rank / rank.max()
    return loud[:, None] - np.abs(boldness[None, :] - loud[:, None])


def _tables(melody, segment, features, weights, similar_tol, energy_scale, liking=None) -> _Tables:
    w = _check_weights(weights)
    level = melody.mean(axis=1)
    change = np.diff(level, prepend=level[0])
    energy = np.array([f.energy for f in features])
    energy = energy / energy.max() if energy.max() > 0 else np.zeros(len(features))
    space = space_usage(features)
    d_energy = energy[None, :] - energy[:, None]
    rise = np.tanh(0.5 * (d_energy + space[None, :] - space[:, None]) / energy_scale)
    alike = 1.0 - np.abs(d_energy) - body_distance(features)
    return _Tables(
        profile=w["profile"] * _standardise(melody) @ _standardise(count_profiles(features, melody.shape[1])).T / melody.shape[1],
        trend=np.where(change > similar_tol, 1, np.where(change < -similar_tol, -1, 0)),
        echo=echo_counts(segment),
        opening=w["energy"] * (1.0 - 2.0 * np.abs(energy - level[0])),
        transition=w["energy"] * np.stack([-rise, alike, rise]),
        tier=w["energy"] * tier_push(level, features),
        repetition=w["repetition"],
        variety=w["variety"],
        liking=w["transition"] * _check_liking(liking, len(features)),
    )


def _terms(t: _Tables, count, history, echo_move, cand) -> tuple[np.ndarray, ...]:
    """Weighted profile, repetition, energy, variety and transition terms of moving to `cand` at `count`.

    count, echo_move and cand are integers or integer arrays that broadcast together;
    history (..., VARIETY_WINDOW) holds the moves of the counts before, the latest last
    (-1 before the first count), its leading axes broadcasting with them too. echo_move
    is the move danced at the count this one echoes (-1 for none). The compiled beam
    (`_beam_kernel`) sums the same terms in the same order.
    """
    count, history, echo_move, cand = (np.asarray(x) for x in (count, history, echo_move, cand))
    prev = history[..., -1]
    energy = np.where(prev < 0, t.opening[cand], t.transition[t.trend[count] + 1, np.maximum(prev, 0), cand])
    energy = energy + t.tier[count, cand]
    echoed = (echo_move >= 0) & (cand == echo_move)
    repetition = t.repetition * echoed
    liked = np.where(prev < 0, 0.0, t.liking[np.maximum(prev, 0), cand])
    return t.profile[count, cand], repetition, energy, -t.variety * _recency(history, cand) * ~echoed, liked


def _recency(history: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """VARIETY_DECAY ** (age - 1), age the counts since `cand` was last danced in `history`, 0 if it was not."""
    w = history.shape[-1]
    last = np.where(history == cand[..., None], np.arange(w), -1).max(axis=-1)
    return np.where(last >= 0, VARIETY_DECAY ** (w - 1 - last), 0.0)


def _histories(moves: np.ndarray) -> np.ndarray:
    """(..., P, VARIETY_WINDOW) the moves before each count of dances (..., P), -1 before the first."""
    pad = np.full((*moves.shape[:-1], VARIETY_WINDOW), -1, dtype=int)
    padded = np.concatenate([pad, moves], axis=-1)
    return np.stack([padded[..., k:k + VARIETY_WINDOW] for k in range(moves.shape[-1])], axis=-2)


def _stacked(terms) -> np.ndarray:
    return np.stack(np.broadcast_arrays(*terms))


def _lock_plan(adjacency: np.ndarray, locks: dict[int, int], p: int,
               allowed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Moves each count may take so every later lock stays reachable through the graph, and the
    counts whose transition may leave the graph because two locks cannot be joined in time.

    With `allowed` (Q,) or (P, Q) only those moves are taken (at every count, or each count
    its own; a lock holds at its own count whatever it is), and only where the dance can go
    on to the song's end through allowed moves, so no path of the beam dead-ends. A backward
    pass from the last count; every move is its own neighbour (`_adjacency`), so under one
    mask for every count the counts after the last lock allow every move it does, and it
    stops where the earlier counts can only repeat the same moves.
    """
    q = len(adjacency)
    ok = np.ones(q, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    per_count = ok.ndim == 2
    ok = np.broadcast_to(ok, (p, q))
    reach = ok.copy()
    jump = np.zeros(p, dtype=bool)
    if not locks and ok.all():
        return reach, jump
    first = min(locks) if locks else -1
    for count in range(p - 1, -1, -1):
        onward = np.ones(q, dtype=bool) if count == p - 1 else adjacency @ reach[count + 1]
        if count in locks:
            reach[count] = False
            reach[count, locks[count]] = True
            if not onward[locks[count]]:
                jump[count + 1] = True
        else:
            reach[count] = onward & ok[count]
            if not per_count and count < first and np.array_equal(reach[count], reach[count + 1]):
                reach[:count] = reach[count]  # a fixed point: every earlier count allows the same moves
                break
    return reach, jump


def _check_locks(locked, p: int, q: int) -> dict[int, int]:
    out = {}
    for count, move in (locked or {}).items():
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
            raise ValueError(f"locked count {count!r} is not an integer")
        if isinstance(move, bool) or not isinstance(move, (int, np.integer)):
            raise ValueError(f"locked move {move!r} at count {count} is not an integer")
        if not 0 <= count < p:
            raise ValueError(f"locked count {count} is out of range: the song has {p} eight-counts")
        if not 0 <= move < q:
            raise ValueError(f"locked move {move} at count {count} is out of range: the vocabulary has {q} moves")
        out[int(count)] = int(move)
    return out


def choreograph(count_melody, count_segment, features: list[MoveFeatures], graph: MoveGraph,
                beam_width: int = DEFAULT_BEAM_WIDTH, locked: dict[int, int] | None = None, seed: int = 0,
                weights: dict[str, float] | None = None, similar_tol: float = 0.05,
                energy_scale: float = 0.25, liking=None, order: str = "left_to_right",
                tables: _Tables | None = None, allowed=None) -> Choreography:
    """Pick one move per eight-count by beam search (seed Algorithm 3), keeping locked counts.

    count_melody (P, K) is the melody line at each count's K half-beats, count_segment (P,)
    its section label. `locked` maps count -> move. The seed only orders moves whose scores
    tie, so the result is deterministic for the same inputs and seed. A count's melody is
    "level" when its mean moves less than `similar_tol` from the previous count's;
    `energy_scale` is the rise in (energy + space) / 2, as fractions of the vocabulary's
    largest, that earns most of the energy term. `liking` (Q, Q) is the animator's learned
    liking of one move after another (the transition term; none: zero).

    `order` "left_to_right" extends the dances from the first count; "highlights_first"
    first places the best-fitting move on the song's strongest peaks (`highlight_counts`)
    and then fills in around them, as the seed suggests: the peaks are held like locks,
    the lock plan steers towards them from before and the beam extends from after. Locks
    are kept in both orders. `tables` are unit-weight tables of this song and vocabulary
    from `score_tables`, built once and scaled here by `weights` and `liking`, so repeated
    searches of one song skip building them. `allowed` (Q,) bool limits the search to those
    moves (`tempos.playable`: the ones the song's tempo does not topple), or (P, Q) each
    count to its own (`steadying`: not the move a dance fell in there), locked moves aside;
    where they cannot fill the song through the graph, it is ignored.
    """
    melody, segment = _validate(count_melody, count_segment, features, graph)
    if isinstance(beam_width, bool) or not isinstance(beam_width, (int, np.integer)) or beam_width < 1:
        raise ValueError(f"beam_width must be a positive integer, got {beam_width!r}")
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    p, q = melody.shape[0], len(features)
    locks = _check_locks(locked, p, q)
    if tables is None:
        t = _tables(melody, segment, features, weights, similar_tol, energy_scale, liking)
    elif tables.profile.shape != (p, q):
        raise ValueError(f"the tables are for {tables.counts} counts and {tables.moves} moves, not {p} and {q}")
    else:
        t = weighted(tables, weights, liking)
    adjacency = _adjacency(graph, q)
    allowed = _check_allowed(allowed, q, adjacency, locks, p)
    if order == "highlights_first":
        locks = {**_highlight_moves(t, adjacency, locks, melody.mean(axis=1), allowed), **locks}
    return _score(t, _beam(t, adjacency, locks, beam_width, seed, allowed))


def _check_allowed(allowed, q: int, adjacency: np.ndarray, locks: dict[int, int], p: int) -> np.ndarray | None:
    """`allowed` as a (Q,) or (P, Q) bool array, or None when it allows every move or cannot fill the song."""
    if allowed is None:
        return None
    allowed = np.asarray(allowed, dtype=bool)
    if allowed.shape not in ((q,), (p, q)):
        raise ValueError(f"allowed must hold one flag per move ({q}), for every count or for each of the {p}, "
                         f"got shape {allowed.shape}")
    if allowed.all() or not _lock_plan(adjacency, locks, p, allowed)[0][0].any():
        return None
    return allowed


def highlight_counts(level: np.ndarray, echo: np.ndarray, spacing: int = HIGHLIGHT_SPACING) -> list[int]:
    """The song's strongest peaks: in each run of `spacing` counts, the count of highest melody level.

    Counts that repeat an earlier section (`echo_counts` >= 0) are left out: the
    repetition term carries the moves of the first occurrence to them, so the chorus is
    placed once, where it first plays.
    """
    out = []
    for start in range(0, len(level), spacing):
        window = np.arange(start, min(start + spacing, len(level)))
        window = window[echo[window] < 0]
        if window.size:
            out.append(int(window[np.argmax(level[window])]))
    return out


def _highlight_moves(t: _Tables, adjacency: np.ndarray, locks: dict[int, int], level: np.ndarray,
                     allowed: np.ndarray | None = None) -> dict[int, int]:
    """Each unlocked highlight's move: the best profile among the moves from which every lock stays reachable."""
    reach, _ = _lock_plan(adjacency, locks, t.counts, allowed)
    out = {}
    for count in highlight_counts(level, t.echo):
        if count not in locks:
            fit = np.where(reach[count], t.profile[count], -np.inf)
            out[count] = int(np.argmax(fit))
    return out


def _beam(t: _Tables, adjacency: np.ndarray, locks: dict[int, int], beam_width: int, seed: int,
          allowed: np.ndarray | None = None) -> np.ndarray:
    """The best dance the beam of `beam_width` finds from the first count, the locked counts kept."""
    p, q = t.counts, t.moves
    reach, jump = _lock_plan(adjacency, locks, p, allowed)
    rank = np.empty(q, dtype=np.int64)
    rank[np.random.default_rng(seed).permutation(q)] = np.arange(q)
    return _beam_kernel(
        np.ascontiguousarray(t.profile, dtype=float), np.ascontiguousarray(t.trend, dtype=np.int64),
        np.ascontiguousarray(t.echo, dtype=np.int64), np.ascontiguousarray(t.opening, dtype=float),
        np.ascontiguousarray(t.transition, dtype=float), np.ascontiguousarray(t.tier, dtype=float),
        float(t.repetition), float(t.variety),
        np.ascontiguousarray(np.broadcast_to(t.liking, (q, q)), dtype=float), np.ascontiguousarray(adjacency),
        reach, jump, np.argsort(rank), int(beam_width), VARIETY_WINDOW, VARIETY_DECAY)


def compile_search() -> None:
    """Load (or compile, on a cold cache) the compiled search now, so that the first dance a process
    searches does not wait for it: the service's search processes call it when they start."""
    q = 2
    _beam_kernel(np.zeros((1, q)), np.zeros(1, dtype=np.int64), np.full(1, -1, dtype=np.int64), np.zeros(q),
                 np.zeros((3, q, q)), np.zeros((1, q)), 0.0, 0.0, np.zeros((q, q)), np.ones((q, q), dtype=bool),
                 np.ones((1, q), dtype=bool), np.zeros(1, dtype=bool), np.arange(q, dtype=np.int64), 1,
                 VARIETY_WINDOW, VARIETY_DECAY)


@numba.njit(cache=True)
def _beam_kernel(profile, trend, echo, opening, transition, tier, repetition, variety, liking, adjacency,
                 reach, jump, by_rank, beam_width, window, decay):  # pragma: no cover - compiled
    """`_beam`'s search, compiled: the terms of `_terms`, summed in its order, for every path and move.

    The beam keeps the `beam_width` best extensions, ties ordered by the parent path, then by
    the seeded rank of the move, as a sort on (-score, parent, rank) would.
    """
    p, q = profile.shape
    paths = np.zeros((1, p), dtype=np.int64)
    total = np.zeros(1)
    recency = np.zeros(q)
    for count in range(p):
        n = len(total)
        scores = np.full(n * q, -np.inf)
        for b in range(n):
            prev = paths[b, count - 1] if count > 0 else -1
            echo_move = paths[b, echo[count]] if echo[count] >= 0 else -1
            recency[:] = 0.0
            for k in range(window):  # oldest first, so the latest use of a move is the one that stays
                c = count - window + k
                if c >= 0:
                    recency[paths[b, c]] = decay ** (window - 1 - k)
            for m in range(q):
                if count == 0 or jump[count]:
                    if not reach[count, m]:
                        continue
                elif not (adjacency[prev, m] and reach[count, m]):
                    continue
                echoed = echo_move >= 0 and m == echo_move
                energy = opening[m] if prev < 0 else transition[trend[count] + 1, prev, m]
                energy = energy + tier[count, m]
                liked = 0.0 if prev < 0 else liking[prev, m]
                step = profile[count, m] + (repetition if echoed else 0.0) + energy
                step = step + (0.0 if echoed else -variety * recency[m]) + liked
                scores[b * q + m] = total[b] + step
        finite = 0
        for i in range(n * q):
            if np.isfinite(scores[i]):
                finite += 1
        n_keep = min(beam_width, finite)
        cut = np.partition(scores, n * q - n_keep)[n * q - n_keep]
        pool = np.empty(n * q, dtype=np.int64)
        size = 0
        for b in range(n):
            for r in range(q):
                i = b * q + by_rank[r]
                if scores[i] >= cut:
                    pool[size] = i
                    size += 1
        pool = pool[:size]
        keep = pool[np.argsort(-scores[pool], kind="mergesort")[:n_keep]]
        new_paths = paths[keep // q].copy()
        for j in range(n_keep):
            new_paths[j, count] = keep[j] % q
        paths = new_paths
        total = scores[keep]
    return paths[0]


def score_choreography(moves, count_melody, count_segment, features: list[MoveFeatures],
                       weights: dict[str, float] | None = None, similar_tol: float = 0.05,
                       energy_scale: float = 0.25) -> Choreography:
    """Score a given dance (one move per count), e.g. after the animator edited it by hand.

    The graph plays no part in the score; it only limits which dances the search tries.
    """
    return score_with_tables(score_tables(count_melody, count_segment, features, weights, similar_tol, energy_scale),
                             moves)


def score_tables(count_melody, count_segment, features: list[MoveFeatures], weights: dict[str, float] | None = None,
                 similar_tol: float = 0.05, energy_scale: float = 0.25, liking=None) -> _Tables:
    """The score tables of one song and vocabulary, built once to score many edited dances.

    With no weights and no liking they are the unit-weight tables that `weighted` scales.
    """
    melody, segment = _validate(count_melody, count_segment, features, None)
    return _tables(melody, segment, features, weights, similar_tol, energy_scale, liking)


def score_with_tables(tables: _Tables, moves) -> Choreography:
    """Score a dance (one move per count) with tables from `score_tables`."""
    return _score(tables, moves)


def _score(t: _Tables, moves) -> Choreography:
    moves = np.asarray(moves)
    if moves.shape != (t.counts,):
        raise ValueError(f"{moves.size} moves for {t.counts} eight-counts")
    if moves.dtype.kind not in "iu" or moves.min() < 0 or moves.max() >= t.moves:
        raise ValueError(f"a move is outside the vocabulary of {t.moves} moves")
    echo = np.where(t.echo >= 0, moves[np.maximum(t.echo, 0)], -1)
    terms = _stacked(_terms(t, np.arange(len(moves)), _histories(moves), echo, moves))
    choices = [CountChoice(int(m), float(s), {k: float(v) for k, v in zip(TERMS, col)})
               for m, s, col in zip(moves, terms.sum(axis=0), terms.T)]
    return Choreography([c.move for c in choices], choices, float(terms.sum()))


def alternatives(count_index: int, choreography: Choreography, count_melody, count_segment,
                 features: list[MoveFeatures], graph: MoveGraph, top: int = 5,
                 weights: dict[str, float] | None = None, similar_tol: float = 0.05,
                 energy_scale: float = 0.25, include_current: bool = False, liking=None,
                 tables: _Tables | None = None, allowed=None) -> list[CountChoice]:
    """Ranked moves that could replace the one at count_index, keeping the rest of the dance.

    Candidates neighbour both the previous and the next move in the graph (falling back to
    the previous move's neighbours, then to the whole vocabulary, where none do). An
    alternative's score is the part of the dance's total that depends on this count: its
    own terms, the next count's energy term (which compares with it), the variety terms
    of the next VARIETY_WINDOW counts (which look back at it) and of later counts that
    echo it, and their repetition bonus (`count_terms`). So swapping in an alternative changes the
    total by the difference of their scores, and the terms sum to the score. `tables`,
    `liking` and `allowed` are as `choreograph` takes them (a move `allowed` leaves out is
    offered only where no allowed move is).
    """
    melody, segment = _validate(count_melody, count_segment, features, graph)
    p, q = melody.shape[0], len(features)
    moves = [int(m) for m in choreography.moves]
    if len(moves) != p:
        raise ValueError(f"the choreography has {len(moves)} counts but the melody has {p}")
    if isinstance(count_index, bool) or not isinstance(count_index, (int, np.integer)) or not 0 <= count_index < p:
        raise ValueError(f"count_index {count_index!r} is out of range: the song has {p} eight-counts")
    if top < 1:
        raise ValueError(f"top must be at least 1, got {top}")
    if tables is None:
        t = _tables(melody, segment, features, weights, similar_tol, energy_scale, liking)
    else:
        t = weighted(tables, weights, liking)
    adjacency = _adjacency(graph, q)
    l = int(count_index)
    near_prev = adjacency[moves[l - 1]] if l > 0 else np.ones(q, dtype=bool)
    near_next = adjacency[moves[l + 1]] if l < p - 1 else np.ones(q, dtype=bool)
    pool = np.ones(q, dtype=bool) if include_current else np.arange(q) != moves[l]
    ok = np.ones(q, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if ok.shape != (q,):
        raise ValueError(f"allowed must hold one flag per move ({q}), got shape {ok.shape}")
    every = np.ones(q, dtype=bool)
    for mask in (near_prev & near_next & ok, near_prev & ok, ok, near_prev & near_next, near_prev, every):
        cand = np.flatnonzero(mask & pool)
        if cand.size:
            break
    if cand.size == 0:
        return []
    own = count_terms(t, moves, l, cand)
    score = own.sum(axis=0)
    order = np.lexsort((cand, -score))[:top]
    return [CountChoice(int(cand[i]), float(score[i]), {k: float(own[j, i]) for j, k in enumerate(TERMS)})
            for i in order]


def count_terms(t: _Tables, moves, count: int, cand) -> np.ndarray:
    """(len(TERMS), len(cand)) the weighted terms of the dance's total that depend on `count`, for each candidate there.

    A candidate's terms are its own, the next count's energy and transition terms (which
    compare with it), the variety terms of the next VARIETY_WINDOW counts (which look back
    at it) and of the later counts that echo it (an echoed move costs no variety), and the
    repetition bonus of those counts; the rest of the dance
    stays as `moves` has it. What `alternatives` ranks by, and what a preference compares.
    """
    moves = [int(m) for m in moves]
    cand = np.asarray(cand, dtype=int)
    p, l = len(moves), int(count)
    dances = np.tile(np.array(moves, dtype=int), (cand.size, 1))
    dances[:, l] = cand
    histories = _histories(dances)
    echo = moves[t.echo[l]] if t.echo[l] >= 0 else -1
    own = _stacked(_terms(t, l, histories[:, l], echo, cand)).astype(float)
    echoing = np.flatnonzero(t.echo == l)
    for k in sorted(set(range(l + 1, min(p, l + 1 + VARIETY_WINDOW))) | set(echoing.tolist())):
        echo_k = dances[:, t.echo[k]] if t.echo[k] >= 0 else -1
        following = _terms(t, k, histories[:, k], echo_k, dances[:, k])
        if k == l + 1:
            own[2] += following[2]
            own[4] += following[4]
        own[3] += following[3]
    echoes = np.array([moves[k] for k in echoing], dtype=int)
    own[1] += t.repetition * (cand[:, None] == echoes[None, :]).sum(axis=1)
    return own


def choreograph_song(music, features: list[MoveFeatures], graph: MoveGraph, **kwargs) -> Choreography:
    """`choreograph` for an object with `count_melody()` and `count_segment()` (a MusicAnalysis)."""
    return choreograph(music.count_melody(), music.count_segment(), features, graph, **kwargs)
