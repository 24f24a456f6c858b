"""Interface packages the project defines and builds into its venv (``crtk_msgs``)."""
