"""PropNet-style GNN dynamics, its training, and MPPI over pusher velocities."""

from osf_common.allocator import keep_freed_memory

# An MPPI replan frees and remakes hundreds of MB of tensors: see osf_common.allocator.
keep_freed_memory()
