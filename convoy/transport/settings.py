"""Network settings of a topology (``[network]``): which of the shapes of DESIGN §4 it uses."""

from __future__ import annotations

from dataclasses import dataclass

from convoy.settings import setting


@dataclass(frozen=True)
class NetworkSettings:
    """How the sessions of a convoy find each other.

    - ``local``: every process a peer on this host; multicast scouting on loopback on a port derived
      from the fleet name (so two fleets never meet), gossip on. No ports to configure.
    - ``mesh``: every robot's session is a Zenoh router that listens on ``base_port + index`` and
      connects only to the robot ahead (index - 1), like acoustic or tethered links that reach only the
      next robot; data and liveliness hop along the chain. The shore connects to the head.
    - ``hub``: a router at ``hub_endpoint`` (``convoy router`` or zenohd) with robots as clients.

    Apart from this *fleet* network, each robot's camera frames and commands travel on its *body
    link*: on a real robot the on-board driver; in the simulation, with ``body_endpoint`` set, a
    direct link from every agent to the world listening there (so cutting a robot's fleet link
    leaves it its eyes and thrusters). Empty: they ride on the fleet network (the local shape).
    """

    shape: str = setting("local", choices=("local", "mesh", "hub"))
    host: str = setting("127.0.0.1", doc="address robots listen on in the mesh and hub shapes")
    base_port: int = setting(7600, ge=1024, le=65000, doc="first port of the mesh chain")
    hub_endpoint: str = setting("tcp/127.0.0.1:7447", doc="the hub router's endpoint")
    lease_ms: int = setting(1000, ge=100, le=60000, doc="link lease: a frozen peer is noticed after about this long")
    debounce_ms: int = setting(
        0,
        ge=0,
        le=60000,
        doc="a robot leaves the roster once its token has been gone this "
        "long (0: half the lease); rides out a token that flaps on a lossy link",
    )
    body_endpoint: str = setting(
        "",
        doc="where the simulated world listens for the robots' body links (camera in, command out), "
        "e.g. tcp/127.0.0.1:7449; empty: camera and commands ride on the fleet network",
    )
    history_s: float = setting(
        60.0,
        gt=0,
        le=3600,
        doc="seconds of state and telemetry each robot caches, so a shore recovers what an outage that long made it miss",
    )
    telemetry_hz: float = setting(
        0.0,
        ge=0,
        le=1000,
        doc="each robot publishes telemetry at most this often (0: for every camera frame); "
        "for links too slow for one message per frame, e.g. an acoustic modem",
    )
