"""The compiled runtime from Python (ctypes bindings), its Python mirror, and I/O."""
