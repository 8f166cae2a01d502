"""PropNet-style graph dynamics of pushed objects (appendix section 4)."""
