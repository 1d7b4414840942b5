"""Post-test analysis (tracking and global-response error metrics)."""
