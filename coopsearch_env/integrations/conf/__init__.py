"""BenchMARL task configs of this package, laid out as BenchMARL's own ``conf`` folder
(``task/<environment>/<task>.yaml``), so that hydra can search it:
``hydra.searchpath=[pkg://coopsearch_env.integrations.conf]``."""
