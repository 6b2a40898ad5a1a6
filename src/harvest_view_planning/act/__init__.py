"""ACT (Action Chunking with Transformers) view-planning policy.

* :mod:`.config` -- :class:`ACTConfig`, the validated hyper-parameters (``config/act.yaml``);
* :mod:`.model` -- the CVAE network (:class:`ACT`);
* :mod:`.ensembler` -- :class:`TemporalEnsembler`, the paper's weighted chunk average;
* :mod:`.policy` -- :class:`ACTPolicy` (normalisation, loss, checkpoints) and :class:`ActPlanner`,
  the :class:`~harvest_view_planning.episodes.episode.Planner` the episode runner and planner_node drive;
* :mod:`.train` -- ``hvp train``; :mod:`.bench` -- the policy-step benchmark.

Importing this package does not import torch; the submodules do.
"""
