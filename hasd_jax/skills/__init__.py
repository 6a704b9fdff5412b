"""Skill-discovery objectives: LSD's phi with a dual Lipschitz constraint, DIAYN's discriminator,
CDP's VQ-VAE goals."""
