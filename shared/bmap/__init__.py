"""The behavioural-map block: the cell grid, behaviour modes per cell, the build, storage, the route reference.

Modules (imports flow down this list; no cycle): ``grid`` (cells over a map), ``circular``
(circular statistics), ``records`` (windows located in cells and classified), ``modes`` (Mode,
cluster_modes), ``artefact`` (BehaviouralMap, its .npz file, default_bmap_path, model identity),
``coverage`` (reachable cells, aimed-round targets), ``build`` (build_behavioural_map), ``plot``
(plot_behavioural_map), ``route_reference`` (what the controller expects per cell of a route).
"""
