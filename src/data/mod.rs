//! Data formats: the project's reference-set JSON, BOP datasets, synthetic scenes.
