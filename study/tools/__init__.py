"""Tools on logs: replay and counterfactuals, the rerun inspection."""
