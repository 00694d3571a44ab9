//! JSON report (filled in when the pipeline lands).
