"""What a node's own DDS graph says about who can hear whom.

DDS matches a writer and a reader in each participant separately: a peer that has matched our
writer says nothing of whether our writer has matched its reader. What this participant knows is
its graph — every endpoint it has discovered, each with a gid whose first 12 bytes are its
participant's GUID prefix — so "the node that sends X has a reader on Y, and we know it" is a
question this node can answer (the controller's first command, the sim's start with a recorder).
"""
from __future__ import annotations

from rclpy.node import Node


def participants(infos) -> set[bytes]:
    """The participants (12-byte GUID prefixes) of ``TopicEndpointInfo`` entries."""
    return {bytes(i.endpoint_gid[:12]) for i in infos}


def reads_in_participant_of(node: Node, reader_topic: str, publisher_topic: str) -> bool:
    """Whether ``node``'s graph shows a reader of ``reader_topic`` in a participant that
    publishes ``publisher_topic``."""
    owners = participants(node.get_publishers_info_by_topic(publisher_topic))
    return bool(owners & participants(node.get_subscriptions_info_by_topic(reader_topic)))
