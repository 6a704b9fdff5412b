"""Pure-functional environments for hasd-jax; they import nothing from `hasd_jax`."""
from envs_mjx.core import Env, RoomSpec, State, make, register, registered

__all__ = ["Env", "RoomSpec", "State", "make", "register", "registered"]
