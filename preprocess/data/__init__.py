"""What training reads: typed batches, role assignment, shard iteration."""
