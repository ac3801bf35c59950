"""dualres-validate: check logs or an export directory against their contract.

A tool: it may import ``dualres.data`` only (the checks live in ``dualres.data.validate``).
"""
