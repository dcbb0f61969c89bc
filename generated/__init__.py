# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: 65c23da6ebca2c6a650fc73b7eba54eb6756cd4fdccf18952aa83a4ab26121f1
"""Generated model artifacts (read by crane_ctrl.model)."""
