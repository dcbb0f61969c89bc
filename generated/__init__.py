# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: bd341236def8c1f98e15411a9717e671b5fabe2ff03fecc6348c14fe7928e56f
"""Generated model artifacts (read by crane_ctrl.model)."""
