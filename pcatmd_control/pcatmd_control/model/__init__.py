"""The building-ATMD-filter model: building matrices (Eqs. 1-2), state space (Eqs. 3-5), the
complete model (Eqs. 8-10), its linear algebra and its frequency responses.
"""
