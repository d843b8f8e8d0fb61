"""The coordinator side: SSP solving, plan refinement graph, scheduling, HTTP API and the CLI.

Never imports PyBullet or OMPL.
"""
