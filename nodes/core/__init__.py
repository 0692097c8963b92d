"""Small general-purpose nodes: constants, arithmetic and JSON/table output.

They are the engine's own smoke test (`graphs/hello.yaml`) and glue in production graphs.
"""
