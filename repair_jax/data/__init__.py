"""Data: procedural objects (``shapes``), mesh files (``meshio``), surface sampling
(``sampling``), damage (``damage``) and cached training sets (``datasets``)."""
