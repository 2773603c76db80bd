"""mic_sim.constraints"""
