def main():
    print("sim_node")
