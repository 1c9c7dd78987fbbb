"""The Parquet shard contract: schema, atomic writer, manifest."""
