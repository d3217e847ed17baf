"""shapedb service: the lookup server (index in RAM, payloads in LMDB, HTTP)."""
