"""The ``link_faults`` relay's parameters and the ROS-free builder of its fault model
(:class:`fblin_ros.faults.LinkFaults`; the faults and their distributions are described there)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fblin_ros.faults import JITTER_DISTRIBUTIONS, FaultConfig, LinkFaults
from fblin_ros.params.spec import Param, one_of, resolve

_F = FaultConfig()  # the defaults: a perfect link


def _outages(v) -> None:
    if len(v) % 2:
        raise ValueError("outages is a flat list of (start, length) pairs [s]: an even count, "
                         f"got {len(v)} values")
    if any(x < 0 for x in v):
        raise ValueError(f"outage starts and lengths are >= 0 [s], got {list(v)}")


LINK_FAULTS_PARAMS = (
    Param("type", "sensor_msgs/msg/JointState", "the relayed topic's message type "
          "(pkg/msg/Type)", kind="string"),
    Param("drop", _F.drop, "probability that a message is lost (independent draws)",
          minimum=0.0, maximum=1.0),
    Param("burst_rate", _F.burst_rate, "burst outages per second (a Poisson process: "
          "exponential gaps from the end of the previous burst) [1/s]", minimum=0.0),
    Param("burst_length", _F.burst_length, "length of each burst outage: every message lost "
          "[s]", minimum=0.0),
    Param("outages", None, "fixed outages, flat (start, length) pairs in seconds since the first "
          "message, e.g. [2.0, 0.2]", kind="double_array", check=_outages),
    Param("freeze_rate", _F.freeze_rate, "frozen-sensor windows per second (Poisson) [1/s]",
          minimum=0.0),
    Param("freeze_length", _F.freeze_length, "length of a freeze: the last message before it "
          "is sent again instead of each new one, stamp included [s]", minimum=0.0),
    Param("delay", _F.delay, "fixed delay added to every message [s]", minimum=0.0),
    Param("jitter", _F.jitter, "delay jitter [s]: uniform on ±jitter, normal with this "
          "standard deviation, or exponential with this mean (jitter_distribution); the total "
          "delay is clipped at 0", minimum=0.0),
    Param("jitter_distribution", _F.jitter_distribution, " | ".join(JITTER_DISTRIBUTIONS),
          kind="string", check=one_of(*JITTER_DISTRIBUTIONS)),
    Param("jitter_reorders", _F.jitter_reorders, "false: messages keep their order (a release "
          "never precedes the previous one); true: each goes at its own jittered time",
          kind="bool"),
    Param("reorder", _F.reorder, "probability that a message is held back and sent just after "
          "the next one", minimum=0.0, maximum=1.0),
    Param("reorder_hold", _F.reorder_hold, "a held-back message goes alone after this long "
          "without a next one [s]", minimum=0.0),
    Param("duplicate", _F.duplicate, "probability that a message is sent twice", minimum=0.0,
          maximum=1.0),
    Param("noise_std", _F.noise_std, "standard deviation of Gaussian noise added to "
          "noise_fields (in the fields' units)", minimum=0.0),
    Param("noise_fields", None, "fields to disturb, dotted paths into the message (e.g. "
          "position, velocity, pose.pose.position.x): numbers or arrays of numbers",
          kind="string_array"),
    Param("seed", _F.seed, "seed of every random draw", kind="int"),
    Param("depth", 1, "messages the subscription keeps (reliable): 1 forwards the newest when "
          "the relay falls behind (no queueing delay of its own); more relays a backlog in order",
          kind="int", minimum=1),
    Param("diagnostics_period", 1.0, "seconds between the counts on /diagnostics [s]",
          minimum=0.01),
)


def link_faults_from_params(values: Mapping[str, Any] | None = None) -> LinkFaults:
    """The fault model a ``link_faults`` params section describes (``ValueError`` names a bad
    value)."""
    v = resolve(LINK_FAULTS_PARAMS, values or {})
    o = list(v["outages"] or [])
    _outages(o)
    return LinkFaults(FaultConfig(
        drop=v["drop"], burst_rate=v["burst_rate"], burst_length=v["burst_length"],
        outages=tuple((o[i], o[i + 1]) for i in range(0, len(o), 2)),
        freeze_rate=v["freeze_rate"], freeze_length=v["freeze_length"], delay=v["delay"],
        jitter=v["jitter"], jitter_distribution=v["jitter_distribution"],
        jitter_reorders=v["jitter_reorders"], reorder=v["reorder"],
        reorder_hold=v["reorder_hold"], duplicate=v["duplicate"], noise_std=v["noise_std"],
        noise_fields=tuple(v["noise_fields"] or ()), seed=v["seed"]))
