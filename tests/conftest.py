import os
import tempfile

import jax

# Tests compile the same programs more than once (MJX compiles cost 10-30 s on a 2-core CPU):
# a per-run compilation cache lets a repeated compile be a cache hit.
jax.config.update("jax_compilation_cache_dir", os.path.join(tempfile.gettempdir(), "sfjax-test-jax-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
