"""Compiled helpers of the model layer (C++, built by ``build.py`` with the system compiler)."""
