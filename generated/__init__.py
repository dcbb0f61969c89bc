# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: b6948116078bafec30d9fa3f45ce622711e08472a3167ce38150f8d86587e91e
"""Generated model artifacts (read by crane_ctrl.model)."""
