"""Domain operations shared by the HTTP API, the 3D view, the CLI and the bridge.

They take a database session (and artefacts where needed), validate what they are given and raise
``NotFound``, ``Conflict`` or ``server.core.records.FormatError`` (a ValueError); the API maps those to
404, 409 and 422. Nothing here imports the API.
"""
