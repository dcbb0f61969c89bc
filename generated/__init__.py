# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: b11dcc0e7b2b90f23de01b35a4fab1c38cbfb67017a8aa4e3667e0a9696b7ea5
"""Generated model artifacts (read by crane_ctrl.model)."""
