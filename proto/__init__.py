"""The LatticeTwin contract: constants, catalog, messages, keys, codec, bus and client."""
