"""crp's flight code for the companion computer (Collision Recovery Pipeline nodes).

Pure code: nodes take samples and return messages. Imports the standard library and numpy only.
"""
