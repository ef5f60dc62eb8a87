"""Process helpers below every layer: the compiled kernels (:mod:`~swarm.runtime.jit`), the
CPU wake-up latency request (:mod:`~swarm.runtime.cpu_latency`) and the progress bar
(:mod:`~swarm.runtime.progress`)."""
