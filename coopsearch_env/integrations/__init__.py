"""Adapters of the vector environment to learning libraries.

Each module imports its library at the top, so import a module only when its library is
installed; ``coopsearch_env.vector.sb3_vec_env`` and ``torchrl_env`` do so lazily.
"""
