"""hasd-jax: Human-aligned Skill Discovery (HaSD, alpha-HaSD) as one jitted, vmapped JAX trainer.

docs/design.md maps the modules and how a group's data flows through them.
"""
