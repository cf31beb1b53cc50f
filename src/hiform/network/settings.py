"""Network and failure settings of a sampled-data formation flight, as validated data.

These objects say *what* the links and the faults are; the compiled loop of
:mod:`hiform.engine.sampled` consumes them as arrays (:func:`network_arrays`), and the per-drone
runtime reads the same objects, so the simulator and the runtime share one definition.

Link model (one link per follower: its incoming link from its leader)
--------------------------------------------------------------------
* The leader publishes its sampled state (position, world velocity, sample time) every
  ``control_rate / link_rate`` of its control samples (``rate_hz``; default: the control rate).
* A message sent at ``t_s`` arrives at ``t_s + latency_s + J`` with ``J`` uniform in
  ``[0, jitter_s]``; links are first-in first-out: a message is delivered no earlier than the one
  sent before it (no reordering).
* A message is lost with probability ``loss`` (Bernoulli), or by a two-state Gilbert-Elliott chain
  (``burst``): in the good state the loss probability is ``loss``, in the bad state
  ``loss_in_bad``; the chain starts good when the link starts and moves once per message.
* The follower reads its link at its own sample instants and uses the newest delivered sample,
  held (``policy="hold"``) or extrapolated with the sample's velocity (``"extrapolate"``);
  before its first sample it uses its leader's initial position (known from the formation),
  at rest.

Every random number (loss, jitter, the Gilbert-Elliott moves, clock phases) is a draw of the
counter-based generator :func:`hiform.network.keyed.keyed_uniform`, keyed by the seed, the
stream, the sender, the receiver and the sender's sample index, so any process that knows the
key draws the same number.

Failures and re-attachment
--------------------------
* ``Fault(drone, time_s, kind)``: ``"silent"`` (stops publishing, flies on) or ``"motor-off"``
  (thrust and moments zero, stops publishing).
* A follower that has heard nothing on its link for ``timeout_s`` re-attaches to its nearest
  ancestor above the unheard leader that has not failed, with the composed offset (its setpoint
  is the new leader's position plus the sum of the offsets on the tree path between them), so the
  shape is kept; the new link takes the follower's own link settings. When its own leader is
  heard again the follower goes back to it. With no live ancestor (the root failed), the first
  live drone by (level, name) becomes the root and follows the reference plus its own composed
  offset from the old root; the other orphans attach to it.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from hiform.errors import ConfigError, finite_float, shown

__all__ = ["POLICIES", "FAULT_KINDS", "DEFAULT_TIMEOUT_S", "GilbertElliott", "LinkSettings",
           "Fault", "Network", "parse_burst", "parse_fault", "network_from_table"]

POLICIES = ("hold", "extrapolate")
"""What a follower does with its newest leader sample between arrivals."""

FAULT_KINDS = ("silent", "motor-off")
"""Kinds of drone failure the simulator injects (the runtime adds process-level ones)."""

DEFAULT_TIMEOUT_S = 0.5
"""Seconds without a message from its leader after which a follower re-attaches (50 periods of a
100 Hz link)."""


def _number(value: Any, where: str, *, low: float = 0.0, high: float = math.inf,
            low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # "20" is text, not a number
        raise ConfigError(f"{where} must be a number, got {shown(value)}")
    f = finite_float(value)
    if f is None or f < low or (low_open and f == low) or f > high:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ConfigError(f"{where} must be a number in {interval}, got {shown(value)}")
    return f


@dataclass(frozen=True, slots=True, kw_only=True)
class GilbertElliott:
    """Two-state burst loss: the chain moves good -> bad with ``p_good_to_bad`` and bad -> good
    with ``p_bad_to_good`` at every message; a message sent in the bad state is lost with
    ``loss_in_bad`` (in the good state, with the link's ``loss``)."""

    p_good_to_bad: float
    p_bad_to_good: float
    loss_in_bad: float = 1.0

    def __post_init__(self):
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_in_bad"):
            _number(getattr(self, name), f"burst {name}", high=1.0)

    def text(self) -> str:
        return f"{self.p_good_to_bad:g}:{self.p_bad_to_good:g}:{self.loss_in_bad:g}"


def parse_burst(text: str | None) -> GilbertElliott | None:
    """``"p_good_to_bad:p_bad_to_good[:loss_in_bad]"`` as a :class:`GilbertElliott`.

    >>> parse_burst("0.05:0.5")
    GilbertElliott(p_good_to_bad=0.05, p_bad_to_good=0.5, loss_in_bad=1.0)
    """
    if text is None:
        return None
    parts = str(text).split(":")
    if len(parts) not in (2, 3):
        raise ConfigError(f"burst {shown(text)} must be p_good_to_bad:p_bad_to_good[:loss_in_bad]")
    values = []
    for part in parts:
        try:
            values.append(float(part))
        except ValueError:
            raise ConfigError(f"burst {shown(text)}: {shown(part)} is not a number") from None
    return GilbertElliott(p_good_to_bad=values[0], p_bad_to_good=values[1],
                          loss_in_bad=values[2] if len(values) == 3 else 1.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class LinkSettings:
    """One follower's incoming link (module docstring).

    Attributes
    ----------
    rate_hz : float or None
        Messages per second (None: the control rate); the control rate must be a whole multiple.
    latency_s : float
        Fixed delay [s].
    jitter_s : float
        Extra delay, uniform in ``[0, jitter_s]`` [s].
    loss : float
        Loss probability (Bernoulli; in the good state of ``burst``).
    burst : GilbertElliott or None
        Burst loss model.
    policy : {"hold", "extrapolate"}
        What the follower does with its newest sample.
    """

    rate_hz: float | None = None
    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    burst: GilbertElliott | None = None
    policy: str = "hold"

    def __post_init__(self):
        if self.rate_hz is not None:
            _number(self.rate_hz, "link rate_hz", low=0.0, low_open=True)
        _number(self.latency_s, "link latency_s", high=3600.0)
        _number(self.jitter_s, "link jitter_s", high=3600.0)
        _number(self.loss, "link loss", high=1.0)
        if self.burst is not None and not isinstance(self.burst, GilbertElliott):
            raise ConfigError(f"link burst must be a GilbertElliott, got {shown(self.burst)}")
        if self.policy not in POLICIES:
            raise ConfigError(f"link policy {shown(self.policy)} is not one of {', '.join(POLICIES)}")

    @property
    def ideal(self) -> bool:
        """No delay and no loss (the link rate may still differ from the control rate)."""
        return (self.latency_s == 0 and self.jitter_s == 0 and self.loss == 0
                and (self.burst is None or (self.burst.p_good_to_bad == 0)))

    def as_dict(self) -> dict[str, Any]:
        return {"rate_hz": self.rate_hz, "latency_s": self.latency_s, "jitter_s": self.jitter_s,
                "loss": self.loss, "burst": None if self.burst is None else self.burst.text(),
                "policy": self.policy}


@dataclass(frozen=True, slots=True)
class Fault:
    """Drone ``drone`` (a name) fails at ``time_s`` in the way ``kind`` (:data:`FAULT_KINDS`)."""

    drone: str
    time_s: float
    kind: str = "silent"

    def __post_init__(self):
        if not isinstance(self.drone, str) or not self.drone:
            raise ConfigError(f"fault drone must be a drone name, got {shown(self.drone)}")
        _number(self.time_s, f"fault {self.drone} time_s")
        if self.kind not in FAULT_KINDS:
            raise ConfigError(f"fault {self.drone}: kind {shown(self.kind)} is not one of "
                              f"{', '.join(FAULT_KINDS)}")

    def text(self) -> str:
        return f"{self.drone}@{self.time_s:g}:{self.kind}"


def parse_fault(text: str, kinds: tuple[str, ...] = FAULT_KINDS) -> Fault:
    """``"NAME@SECONDS[:KIND]"`` as a :class:`Fault` (kind default ``silent``).

    >>> parse_fault("f4@8")
    Fault(drone='f4', time_s=8.0, kind='silent')
    """
    name, at, rest = str(text).partition("@")
    if not at or not name:
        raise ConfigError(f"fault {shown(text)} must be NAME@SECONDS[:KIND]")
    when, _, kind = rest.partition(":")
    try:
        time_s = float(when)
    except ValueError:
        raise ConfigError(f"fault {shown(text)}: {shown(when)} is not a time in seconds") from None
    kind = kind or "silent"
    if kind not in kinds:
        raise ConfigError(f"fault {shown(text)}: kind {shown(kind)} is not one of {', '.join(kinds)}")
    return Fault(name, time_s, kind)


@dataclass(frozen=True, slots=True, kw_only=True)
class Network:
    """The links of a formation: settings for all, per-follower overrides, and the timeout.

    Attributes
    ----------
    link : LinkSettings
        Every follower's incoming link, unless ``links`` overrides it.
    links : mapping of str to LinkSettings
        Per-follower overrides, by the follower's name.
    timeout_s : float
        Seconds without a message after which a follower re-attaches (``inf``: never).
    """

    link: LinkSettings = field(default_factory=LinkSettings)
    links: Mapping[str, LinkSettings] = field(default_factory=dict)
    timeout_s: float = DEFAULT_TIMEOUT_S

    def __post_init__(self):
        if not isinstance(self.link, LinkSettings):
            raise ConfigError(f"network link must be a LinkSettings, got {shown(self.link)}")
        for name, s in dict(self.links).items():
            if not isinstance(s, LinkSettings):
                raise ConfigError(f"network links[{name!r}] must be a LinkSettings, got {shown(s)}")
        t = self.timeout_s
        if isinstance(t, bool) or not isinstance(t, numbers.Real) or not (t == math.inf or (
                finite_float(t) is not None and t > 0)):
            raise ConfigError(f"network timeout_s must be a positive number of seconds or inf, got {shown(t)}")

    def for_drone(self, name: str) -> LinkSettings:
        return self.links.get(name, self.link)

    def with_link(self, **changes) -> "Network":
        """This network with ``changes`` applied to the shared link settings."""
        return replace(self, link=replace(self.link, **changes))

    def as_dict(self) -> dict[str, Any]:
        return {"link": self.link.as_dict(), "links": {k: v.as_dict() for k, v in self.links.items()},
                "timeout_s": None if self.timeout_s == math.inf else self.timeout_s}


_LINK_KEYS = ("rate_hz", "latency_ms", "jitter_ms", "loss", "burst", "policy")


def link_from_table(table: Mapping[str, Any], where: str, base: LinkSettings | None = None,
                    *, timeout: bool = False) -> LinkSettings:
    """A :class:`LinkSettings` from a formation file's table (times in ms there, as on the command
    line), over ``base``."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table, got {shown(table)}")
    valid = _LINK_KEYS + (("timeout_s",) if timeout else ())
    unknown = sorted(set(table) - set(valid))
    if unknown:
        raise ConfigError(f"{where}: unknown key {shown(unknown[0])}; valid: {', '.join(valid)}")
    base = base or LinkSettings()
    changes: dict[str, Any] = {}
    try:
        if "rate_hz" in table:
            changes["rate_hz"] = _number(table["rate_hz"], f"{where}.rate_hz", low_open=True)
        if "latency_ms" in table:
            changes["latency_s"] = _number(table["latency_ms"], f"{where}.latency_ms") / 1e3
        if "jitter_ms" in table:
            changes["jitter_s"] = _number(table["jitter_ms"], f"{where}.jitter_ms") / 1e3
        if "loss" in table:
            changes["loss"] = _number(table["loss"], f"{where}.loss", high=1.0)
        if "burst" in table:
            changes["burst"] = parse_burst(table["burst"])
        if "policy" in table:
            changes["policy"] = table["policy"]
        return replace(base, **changes)
    except ConfigError as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith(where) else f"{where}: {text}") from None


def network_from_table(table: Mapping[str, Any] | None, drone_links: Mapping[str, Mapping],
                       where: str = "[network]") -> Network | None:
    """The :class:`Network` of a formation file: its ``[network]`` table (link keys and
    ``timeout_s``) and the ``[drone.link]`` tables by drone name; None when the file has neither."""
    if table is None and not drone_links:
        return None
    table = dict(table) if isinstance(table, Mapping) else ({} if table is None else table)
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    link = link_from_table(table, where, timeout=True)
    timeout = table.get("timeout_s", DEFAULT_TIMEOUT_S)
    if isinstance(timeout, str) and timeout.strip().lower() == "inf":
        timeout = math.inf
    links = {name: link_from_table(t, f"drone {name!r} [drone.link]", link)
             for name, t in drone_links.items()}
    try:
        return Network(link=link, links=links, timeout_s=timeout)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
