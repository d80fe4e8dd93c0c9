//! (placeholder: filled by the perch-core work)
