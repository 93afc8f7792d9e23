"""pbmsim: YAML scene → pydantic spec (validated, with file:line:col errors) → built engine (only
what the scene needs) → chosen solver → MCAP log → replay, diff, golden checks.

The particle-system design of Witkin & Baraff's SIGGRAPH course notes *Physically Based Modeling*.
"""

__version__ = "0.1.0"
