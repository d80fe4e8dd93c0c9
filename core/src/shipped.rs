//! (placeholder: the shipped actor sizes, filled by the deploy work)
