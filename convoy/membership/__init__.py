"""Membership: the liveliness roster and the choice of the robot to follow."""

from convoy.membership.roster import Member, Roster

__all__ = ["Member", "Roster"]
