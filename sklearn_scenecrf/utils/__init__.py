"""Private helpers shared across the subpackages (as ``sklearn.utils._*``): array checks,
HiGHS, voxel keys, numba, argument types.  Nothing here is public API.
"""
