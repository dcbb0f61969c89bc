# GENERATED FILE - DO NOT EDIT.
# Made by `python -m derive` (make derive) from derive/codegen.py.
# Inputs (the .py files of derive/) sha256: b4d73df753229a156de8b0a840dbab494eca5f7535fa0fcd5bb0149b0c856daa
"""Generated model artifacts (read by crane_ctrl.model)."""
