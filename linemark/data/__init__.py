"""Sequences and synthetic data: the sequence format (``sequence``), the procedural parking lot
(``layout``/``world``), the fisheye renderer (``render``), presets and ``generate_sequence`` (``synth``).

Import from the modules, e.g. ``from linemark.data.sequence import Sequence`` and
``from linemark.data.synth import generate_sequence``; see ``docs/sequence_format.md`` and
``docs/synthetic_world.md``.
"""
