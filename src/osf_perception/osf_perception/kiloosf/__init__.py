"""KiloOSF: object-centric neural scattering functions as grids of tiny MLPs (appendix section 2).

Modules, in the order of the method: ``encoding`` (frequency encodings), ``tiny_mlps`` (many small
networks evaluated in one grouped call), ``model`` (one object's scattering function, its
occupancy and its file), ``scene`` (a scene's models stacked for rendering), ``rays`` (cameras,
boxes, first hits), ``renderer`` (compositional volume rendering), ``silhouette`` (batched masks
by occupancy projection), ``training`` (fitting a model to simulated views).
"""

from osf_common.allocator import keep_freed_memory

# A render frees and remakes tens of MB of tensors: see osf_common.allocator.
keep_freed_memory()
