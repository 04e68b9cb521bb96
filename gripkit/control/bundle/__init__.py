"""The weights bundle: its contents, the file, its checks, and the demo weights that ship."""
