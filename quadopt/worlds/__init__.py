"""Shipped worlds (JSON package data); list them with :func:`quadopt.world.shipped_worlds`."""
