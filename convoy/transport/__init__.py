"""Zenoh transport: sessions for the network shapes, shared CLI flags (zenoh imported lazily)."""

from convoy.transport.session import (
    NetworkOptions,
    add_network_arguments,
    as_flags,
    body_network,
    multicast_port,
    open_session,
    options_from_args,
    robot_network,
    shore_network,
    zenoh_config,
)
from convoy.transport.settings import NetworkSettings
from convoy.transport.signals import install_signal_handlers

__all__ = [
    "NetworkOptions",
    "NetworkSettings",
    "add_network_arguments",
    "as_flags",
    "body_network",
    "install_signal_handlers",
    "multicast_port",
    "open_session",
    "options_from_args",
    "robot_network",
    "shore_network",
    "zenoh_config",
]
