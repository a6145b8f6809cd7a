"""The feature cache: ``naming`` (the feature config, its hash, the folder ``--cache`` names),
``schema`` (the parquet file and its writer), ``digest`` (each file's sha256 beside it),
``feature_set`` (``FeatureSet``) and ``load`` (what is cached, selective loading)."""

from peac.cache.digest import digest_path, verify_digest, write_digest
from peac.cache.feature_set import FeatureSet, Provenance, dataset_layout
from peac.cache.load import (SOURCE_FILE, cache_instances, cached_instances, check_instance_key, load_features,
                             read_instance_table, record_dataset_root, recorded_dataset_root, verify_instance_file)
from peac.cache.naming import (FEATURE_TABLES, cache_hash, check_feature_config, feature_cache_dir, instance_path,
                               iou_threshold, is_feature_dir, load_feature_config, resolve_cache_dir,
                               resolve_feature_config)
from peac.cache.schema import (CONTEXT_SCHEMA, CONTEXT_VARIABLES, KEY_COLUMNS, KEY_SCHEMA, METADATA_KEY, ROW_GROUP_ROWS,
                               SCHEMA_VERSION, FeatureFileWriter, cache_schema, read_meta)

__all__ = [
    "CONTEXT_SCHEMA", "CONTEXT_VARIABLES", "FEATURE_TABLES", "KEY_COLUMNS", "KEY_SCHEMA", "METADATA_KEY",
    "ROW_GROUP_ROWS", "SCHEMA_VERSION", "SOURCE_FILE", "FeatureFileWriter", "FeatureSet", "Provenance",
    "cache_hash", "cache_instances", "cache_schema", "cached_instances", "check_feature_config", "check_instance_key",
    "dataset_layout", "digest_path", "feature_cache_dir", "instance_path", "iou_threshold", "is_feature_dir",
    "load_feature_config", "load_features", "read_instance_table", "read_meta", "record_dataset_root",
    "recorded_dataset_root", "resolve_cache_dir", "resolve_feature_config", "verify_digest", "verify_instance_file",
    "write_digest",
]
