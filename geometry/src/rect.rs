//! (filled by the geometry work of issue 14)
