"""The DDS participant of the ROS 2 commands, restricted to this machine by default.

``CYCLONEDDS_URI`` configures Cyclone DDS. When the user has not set it,
:func:`ensure_loopback` sets :data:`LOOPBACK_URI` before the first participant is created:
the loopback interface only, multicast off, the one peer 127.0.0.1, so that nothing vsasfm
publishes leaves the machine unless the user says so (a real robot on another computer:
set ``CYCLONEDDS_URI`` to that network's configuration, docs/howto/ros2.md).

ROS 2 names on the wire (rmw over DDS): the ROS topic ``/camera/image_raw`` is the DDS topic
``rt/camera/image_raw``; ``~/enable`` of the node ``vsasfm`` is ``rt/vsasfm/enable``. QoS:
``sensor_data`` is ROS 2's sensor-data profile (best effort, keep last 5, volatile),
``reliable`` its default profile (reliable, keep last 10, volatile). A best-effort writer
does not reach a reliable reader: the reader's profile must not ask more than the writer
offers.
"""

from __future__ import annotations

import os
import re
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cyclonedds.domain import DomainParticipant

__all__ = ["LOOPBACK_URI", "Bus", "dds_topic", "ensure_loopback", "qos_of"]

LOOPBACK_URI = (
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><Peers>"
    "<Peer address=\"127.0.0.1\"/></Peers><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>100</MaxAutoParticipantIndex></Discovery></Domain></CycloneDDS>")

_NAME = re.compile(r"^~?(/[A-Za-z_][A-Za-z0-9_]*)+$"
                   r"|^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def ensure_loopback() -> str:
    """Set ``CYCLONEDDS_URI`` to :data:`LOOPBACK_URI` unless the user set it; its value."""
    if not os.environ.get("CYCLONEDDS_URI"):
        os.environ["CYCLONEDDS_URI"] = LOOPBACK_URI
    return os.environ["CYCLONEDDS_URI"]


def valid_topic(name: str) -> bool:
    """A ROS 2 topic name vsasfm accepts: ``/a/b``, ``a/b`` or ``~/a`` (letters, digits,
    underscores; no empty token)."""
    return bool(_NAME.match(name))


def dds_topic(name: str, node: str) -> str:
    """The DDS topic of the ROS 2 topic ``name`` of node ``node`` (``~/x`` -> ``rt/node/x``)."""
    if name.startswith("~/"):
        name = f"/{node}/{name[2:]}"
    return "rt/" + name.lstrip("/")


def qos_of(profile: str) -> Any:
    """The Cyclone DDS QoS of a profile name: ``"sensor_data"`` or ``"reliable"``."""
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.util import duration

    if profile == "sensor_data":
        return Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5),
                   Policy.Durability.Volatile)
    if profile == "reliable":
        return Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
                   Policy.History.KeepLast(10), Policy.Durability.Volatile)
    raise ValueError(f"qos: {profile!r} (allowed: 'sensor_data', 'reliable')")


class Bus:
    """One DDS participant (domain ``domain_id``, on loopback unless ``CYCLONEDDS_URI`` says
    otherwise) and the readers and writers of one ROS 2 node named ``node``."""

    def __init__(self, domain_id: int, node: str) -> None:
        uri = ensure_loopback()
        from cyclonedds.core import DDSException
        from cyclonedds.domain import DomainParticipant

        from ..errors import ConfigError

        self.node = node
        try:
            #: the participant, ``None`` once :meth:`close` has released it
            self.participant: DomainParticipant | None = DomainParticipant(int(domain_id))
        except DDSException as exc:  # a configuration this machine cannot follow
            ours = uri == LOOPBACK_URI
            raise ConfigError(
                f"CYCLONEDDS_URI: cannot create a DDS participant on domain {domain_id} "
                f"({' '.join(str(exc).split())[:120]}) with "
                + ("vsasfm's loopback configuration" if ours else
                   f"the configuration of CYCLONEDDS_URI = {uri[:160]!r}")
                + " (allowed: a Cyclone DDS configuration of this machine's interfaces; "
                "unset, vsasfm uses the loopback interface)") from None
        self._topics: dict[str, Any] = {}

    def live(self) -> DomainParticipant:
        """The participant; ``RuntimeError`` once the bus is closed."""
        if self.participant is None:
            raise RuntimeError(f"the DDS bus of node {self.node!r} is closed")
        return self.participant

    def _topic(self, name: str, msg_type: type) -> Any:
        from cyclonedds.topic import Topic

        dds = dds_topic(name, self.node)
        t = self._topics.get(dds)
        if t is None:
            t = self._topics[dds] = Topic(self.live(), dds, msg_type)
        return t

    def writer(self, name: str, msg_type: type, profile: str = "reliable") -> Any:
        from cyclonedds.pub import DataWriter

        return DataWriter(self.live(), self._topic(name, msg_type), qos_of(profile))

    def reader(self, name: str, msg_type: type, profile: str = "reliable") -> Any:
        from cyclonedds.sub import DataReader

        return DataReader(self.live(), self._topic(name, msg_type), qos_of(profile))

    def publications(self) -> list[tuple[str, str]]:
        """``(DDS topic, DDS type name)`` of every writer discovered so far (the built-in
        ``DCPSPublication`` topic), ours included."""
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication

        rd = getattr(self, "_pubs", None)
        if rd is None:
            from cyclonedds.qos import Policy, Qos

            rd = self._pubs = BuiltinDataReader(self.live(), BuiltinTopicDcpsPublication,
                                         Qos(Policy.History.KeepAll))
            self._known: dict[Any, tuple[str, str]] = {}
        for s in rd.read(N=1000):
            self._known[s.key] = (s.topic_name, s.type_name)
        return list(self._known.values())

    def close(self) -> None:
        self._topics.clear()
        self.participant = None
