"""The live web view of a field log (docs/view.md): follower, messages, server, page."""
