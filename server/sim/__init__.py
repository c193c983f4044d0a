"""The simulated world: the pybullet scene, the scripted demonstrator, the virtual Pepper and the
example data made with them. Nothing that plans or learns imports it (pyproject's import contracts).
"""
