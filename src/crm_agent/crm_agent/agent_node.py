def main():
    print("agent_node")
