"""Everything that needs torch: the networks (``nn.Module``), their training loop and their
inference. The methods (``server.learning.methods``) import these only when they fit or load a
network, so a process that lists, validates and serves without one (an API process) never
imports torch."""
