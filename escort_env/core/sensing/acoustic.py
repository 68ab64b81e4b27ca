"""The acoustic link between vehicles: messages late, lost, and (optionally) worse with range and in bursts.

``AcousticLink`` says how the link behaves; ``AcousticChannel`` carries B scenes' messages
through it, period by period (``World`` sends every vehicle's message each control period).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..validation import coerce_fields, require_at_most, require_nonnegative
from .messages import Received

Array = np.ndarray

__all__ = ["AcousticLink", "AcousticChannel"]


@dataclass(frozen=True)
class AcousticLink:
    """Acoustic communication between vehicles.

    Attributes:
        delay: messages (a neighbour's hand position and velocity, the HOV's broadcast e_t and
            v_d) arrive this many seconds after they were sent (rounded to whole control
            periods, so 0.2 s is 0.2 s at any ``control_dt``).
        dropout: probability in [0, 1) that a message from one sender to one receiver is lost,
            drawn independently per pair and step. A lost message is never invented: the
            receiver keeps the last one it got and the observation's mask for that neighbour is 0.
        range_delay: added delay per metre between sender and receiver [s/m] (sound travels at
            about 1500 m/s: 6.7e-4 s/m; a modem's turn-around and scheduling belong in ``delay``).
        range_dropout: added loss probability per metre of range [1/m] (the signal fades with
            range; a pair's loss is at most ``AcousticChannel.MAX_DROPOUT``).
        burst_enter, burst_exit: a Gilbert-Elliott loss process per sender-receiver pair: each
            period a pair in the good state turns bad with probability ``burst_enter`` and a bad
            one recovers with ``burst_exit`` (mean burst 1 / ``burst_exit`` periods); ``burst_enter`` 0: no bursts.
        burst_dropout: the loss probability in the bad state, in [0, 1].
    """

    delay: float = 0.0
    dropout: float = 0.0
    range_delay: float = 0.0
    range_dropout: float = 0.0
    burst_enter: float = 0.0
    burst_exit: float = 0.1
    burst_dropout: float = 1.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        if isinstance(self.delay, bool) or not (np.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"disturbances.acoustic.delay must be a time in seconds >= 0, got {self.delay!r}")
        require_at_most(self, "delay", 60.0, "s", "messages a minute late")
        if isinstance(self.dropout, bool) or not (0.0 <= self.dropout < 1.0):
            raise ValueError(f"disturbances.acoustic.dropout must be a probability in [0, 1), got {self.dropout!r}")
        require_nonnegative(self, ("range_delay", "range_dropout", "burst_enter", "burst_exit", "burst_dropout"))
        require_at_most(self, "range_delay", 0.1, "s/m", "sound fifteen times slower than in water")
        require_at_most(self, "range_dropout", 1.0, "1/m", "a link lost within a metre")
        for name in ("burst_enter", "burst_exit", "burst_dropout"):
            value = getattr(self, name)
            if value > 1:
                raise ValueError(f"disturbances.acoustic.{name} is a probability in [0, 1], got {value!r}")
        if self.burst_enter > 0 and self.burst_exit == 0:
            raise ValueError(
                "disturbances.acoustic.burst_exit must be > 0 where burst_enter is (a burst that never ends)"
            )

    @property
    def per_pair(self) -> bool:
        """Whether each sender-receiver pair has its own delay or loss (range, bursts)."""
        return self.range_delay > 0 or self.range_dropout > 0 or self.burst_enter > 0

    def periods(self, control_dt: float) -> int:
        """The delay in whole control periods of ``control_dt`` [s]."""
        return int(round(self.delay / control_dt))

    @property
    def active(self) -> bool:
        return self.delay > 0 or self.dropout > 0 or self.per_pair


class AcousticChannel:
    """The messages every receiver holds, for B scenes of n vehicles (state of an ``AcousticLink``).

    ``control_dt`` [s] turns the link's delay into control periods.
    ``transmit(message, rngs)`` takes what every vehicle sends this period, (B, n, m) (the layout
    of ``messages.MessageField``), and returns a ``messages.Received``: what every receiver holds
    of every sender, whether it arrived this period, whether any message from that sender ever
    arrived (elsewhere the held values are zeros and must not be used) and its age.
    """

    def __init__(self, link: AcousticLink, control_dt: float) -> None:
        self.link = link
        self.control_dt = control_dt
        self.delay = link.periods(control_dt)  # [control periods]
        #: per-scene delays [control periods] and dropouts (B,) once ``set_magnitude`` was called;
        #: None: every scene has the link's own
        self.delays: Array | None = None
        self.dropouts: Array | None = None
        self.scales: Array | None = None  # (B,) the magnitudes set_magnitude was given
        self._sent: list[Array] = []
        self._keep = 1  # messages kept: the longest pair delay seen + 1 (``per_pair`` links)
        self._bad: Array | None = None  # (B, n, n) the pairs in a loss burst
        self._held: Array | None = None
        self._ever: Array | None = None
        self._count: Array | None = None

    def reset(self, mask: Array | None = None) -> None:
        """Forget everything (or, with a boolean ``mask`` (B,), the scenes it selects)."""
        if mask is None or self._held is None:
            self._sent, self._held, self._ever, self._count = [], None, None, None
            self.age, self._bad, self._keep = None, None, 1
            return
        rows = np.asarray(mask, dtype=bool)
        if self._bad is not None:
            self._bad[rows] = False
        self._held[rows] = 0.0
        self._ever[rows] = False
        self.age[rows] = 0
        self._count[rows] = 0

    #: the largest dropout ``set_magnitude`` gives (a link that still carries something)
    MAX_DROPOUT = 0.95

    def set_magnitude(self, scale: Array, mask: Array | None = None) -> None:
        """Scale the link per scene: scene b's messages ``scale[b]`` × the delay late (rounded to
        whole periods) and lost with ``scale[b]`` × the dropout (at most ``MAX_DROPOUT``), for
        the scenes of the boolean ``mask`` (B,) (all by default); call it after ``reset``."""
        scale = np.asarray(scale, dtype=float)
        B = len(scale)
        if self.delays is None or len(self.delays) != B:
            self.delays = np.full(B, self.delay, dtype=np.int64)
            self.dropouts = np.full(B, self.link.dropout)
            self.scales = np.ones(B)
        rows = np.ones(B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.scales[rows] = scale[rows]
        self.delays[rows] = np.round(self.link.delay * scale[rows] / self.control_dt).astype(np.int64)
        self.dropouts[rows] = np.minimum(self.link.dropout * scale[rows], self.MAX_DROPOUT)

    #: ages [control periods] of the held messages (B, n, n) after the last ``transmit``
    #: (messages carry their send time); 0 on the diagonal, meaningless where never known.
    age: Array | None = None

    def transmit(self, message: Array, rngs: Sequence[np.random.Generator], positions: Array | None = None) -> Received:
        """One period: every vehicle's ``message`` (B, n, m) sent; what every receiver holds.
        ``positions`` (B, n, 3) [m]: where the vehicles are (the range of a ``per_pair`` link)."""
        if self.link.per_pair:
            if positions is None:
                raise ValueError("a link whose delay or loss depends on range needs the vehicles' positions")
            return self._transmit_pairs(message, rngs, np.asarray(positions, dtype=float))
        B, n, m = message.shape
        # one delay and dropout for every scene, or each scene's own (set_magnitude): the same steps
        per_scene = self.delays is not None
        delay = self.delays if per_scene else self.delay
        dropout = self.dropouts if per_scene else np.full(B, self.link.dropout)
        self._sent.append(np.array(message, copy=True))
        self._sent = self._sent[-(int(np.max(delay)) + 1) :]
        if self._held is None:
            self._allocate(B, n, m)
        self._count += 1  # messages sent since each scene's reset
        arrived = np.zeros((B, n, n), dtype=bool)
        due_rows = self._count > delay  # a message sent `delay` periods ago is due now
        if np.any(due_rows):
            arrived[due_rows] = True
            for b in np.flatnonzero(due_rows & (dropout > 0)):  # each scene's own generator, for reproducible scenes
                arrived[b] = rngs[b].random((n, n)) >= dropout[b]
            if per_scene:  # each scene's message from its own delay ago
                due = np.zeros((B, n, m))
                for d in np.unique(delay[due_rows]):
                    scenes = due_rows & (delay == d)
                    due[scenes] = self._sent[-(int(d) + 1)][scenes]
            else:
                due = self._sent[0]
            # (B, 1, n, m): sender j's message, for every receiver
            self._held = np.where(arrived[..., None], due[:, None, :, :], self._held)
        return self._received(message, arrived, delay[:, None, None] if per_scene else delay)

    def _received(self, message: Array, arrived: Array, delay: Array | int) -> Received:
        """What every receiver holds once this period's arrivals (B, n, n) are in ``_held``:
        ages (``delay`` periods where a message came, one more elsewhere), oneself always fresh."""
        n = message.shape[1]
        eye = np.eye(n, dtype=bool)
        self.age = np.where(arrived, delay, self.age + 1)
        self.age[:, eye] = 0
        arrived |= eye  # a vehicle always knows its own state
        self._ever |= arrived
        held = np.where(eye[None, :, :, None], message[:, None, :, :], self._held)
        return Received(held=held, arrived=arrived, ever=self._ever.copy(), age=self.age)

    #: the longest delay a pair's range can give [s] (``AcousticLink.delay``'s own bound)
    MAX_PAIR_DELAY = 60.0

    def _allocate(self, B: int, n: int, m: int) -> None:
        self._held = np.zeros((B, n, n, m))
        self._ever = np.zeros((B, n, n), dtype=bool)
        self.age = np.zeros((B, n, n), dtype=np.int64)
        self._count = np.zeros(B, dtype=np.int64)
        self._bad = np.zeros((B, n, n), dtype=bool)

    def _transmit_pairs(self, message: Array, rngs: Sequence[np.random.Generator], positions: Array) -> Received:
        """``transmit`` where each sender-receiver pair has its own delay and loss: from the range
        between them (receiver i, sender j: d_ij = s_b (delay + range_delay r_ij), p_ij =
        min(s_b (dropout + range_dropout r_ij), MAX_DROPOUT), s_b the scene's magnitude) and,
        in a burst, ``burst_dropout``. Each pair's burst state moves first, then its loss is
        drawn, from the scene's own generator."""
        B, n, m = message.shape
        link = self.link
        scale = (self.scales if self.scales is not None else np.ones(B))[:, None, None]
        r = np.linalg.norm(positions[:, :, None, :] - positions[:, None, :, :], axis=-1)
        seconds = np.minimum(scale * (link.delay + link.range_delay * r), self.MAX_PAIR_DELAY)
        delay = np.round(seconds / self.control_dt).astype(np.int64)
        loss = np.minimum(scale * (link.dropout + link.range_dropout * r), self.MAX_DROPOUT)
        self._sent.append(np.array(message, copy=True))
        self._keep = max(self._keep, int(delay.max()) + 1)
        self._sent = self._sent[-self._keep :]
        if self._held is None:
            self._allocate(B, n, m)
        self._count += 1
        arrived = self._count[:, None, None] > delay  # due: sent ``delay`` periods ago
        for b in range(B):
            rng = rngs[b]
            if link.burst_enter > 0:
                u = rng.random((n, n))
                self._bad[b] = np.where(self._bad[b], u >= link.burst_exit, u < link.burst_enter)
            p = np.where(self._bad[b], link.burst_dropout, loss[b])
            arrived[b] &= rng.random((n, n)) >= p
        for d in np.unique(delay[arrived]):
            b, i, j = np.nonzero(arrived & (delay == d))
            self._held[b, i, j] = self._sent[-(int(d) + 1)][b, j]
        return self._received(message, arrived, delay)
