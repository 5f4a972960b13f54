import os
import tempfile

# Tests run on CPU with the default float32; individual tests opt into float64.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# XLA's persistent compilation cache, shared by this process and the madr subprocesses the tests start
# (they inherit the environment): the suite compiles the same tiny training steps and rollouts many times.
# A compiled program is keyed by its HLO, options and JAX version, so results are unchanged.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(tempfile.gettempdir(), f"madr-xla-cache-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
