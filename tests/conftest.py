import os

# Tests run on CPU with the default float32; individual tests opt into float64.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
