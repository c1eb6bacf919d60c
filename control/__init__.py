"""Control core: robot model, reference path, tracking errors and control laws.

Pure math: nothing here reads a clock, touches a file or keeps module state. Implements
Lam & Dat, "A simple path tracking control of two-wheeled mobile robot" (equation numbers
in the docstrings refer to that paper).
"""
