"""Data: procedural objects (``shapes``: ``generate`` and ``generate_many`` over the class
modules ``chairs``, ``tables``, ``mugs``, built from ``primitives`` and ``legs``), mesh files
(``meshio``, over the OBJ reader ``obj`` and ``cleaning``, whose ``LoadReport`` says what loading
repaired), surface sampling (``sampling``), damage (``damage``) and cached training sets
(``datasets``)."""
