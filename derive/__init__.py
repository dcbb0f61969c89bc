"""Build-time derivation of the two-cable 3-DOF crane model (SymPy -> CasADi / C).

Nothing in here is imported at run time: `crane_ctrl` only reads `generated/`.
"""
