"""mic_sim.control"""
