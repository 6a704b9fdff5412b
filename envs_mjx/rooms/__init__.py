"""Hazard-Room and Push-Room in MuJoCo MJX; importing this package registers
`hazard_room_<robot>` and `push_room_<robot>` for robot in point, car, racecar, doggo, ant."""
from envs_mjx.rooms import lidar, room  # noqa: F401  (room registers the envs)
from envs_mjx.rooms.room import ROBOTS, Room, hazard_room, push_room

__all__ = ["ROBOTS", "Room", "hazard_room", "push_room", "lidar", "room"]
