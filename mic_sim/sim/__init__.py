"""mic_sim.sim"""
