"""Global pre-planning: OMPL in a worker process, and information extraction."""
