//! Links (placeholder while building).
