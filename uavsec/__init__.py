"""uavsec: reproduce and extend "Multi-UAV Trajectory Design for Fair and Secure Communication".

Data flows one way: config -> scenario -> environment -> learner -> run directory -> figures.
"""
__version__ = "0.1.0"
