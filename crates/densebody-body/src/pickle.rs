//! TODO(owner): see docs/formats.md
