"""Data: procedural objects (``shapes``: ``generate`` and ``generate_many`` over the class
modules ``chairs``, ``tables``, ``mugs``, built from ``primitives`` and ``legs``), mesh files
(``meshio``), surface sampling (``sampling``), damage (``damage``) and cached training sets
(``datasets``)."""
