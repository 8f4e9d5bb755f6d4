"""envs/pusht"""
