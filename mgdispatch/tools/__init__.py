"""Developer tools, off the runtime path: ``bench`` (stage timings) and ``synth`` (synthetic cases)."""
