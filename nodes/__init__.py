"""kagura's node library: one subpackage per domain (mesh, audio, face, motion, usd, live).

Each domain keeps its algorithms in plain modules and its node declarations in `nodes.py`;
the registry imports `kagura.nodes.<domain>.nodes` for every domain found here.
"""
