"""Hazard-Room and Push-Room in MuJoCo MJX, for robot in point, car, racecar, doggo, ant
(registered in `envs_mjx.ENVS` as `hazard_room_<robot>` and `push_room_<robot>`)."""
from envs_mjx.rooms.room import ROBOTS, Room, hazard_room, push_room

__all__ = ["ROBOTS", "Room", "hazard_room", "push_room"]
