"""The log format: topics, schemas, the state's coding, the one writer and the one reader."""
