"""Example scenarios of the shapedb service (paper figures 1, 8 and 10) and their helpers.

``fracture.py`` and ``deform.py`` are scripts (``python examples/fracture.py --help``);
``bullet_bodies``, ``modal`` and ``render`` are the simulation helpers they share.
"""
