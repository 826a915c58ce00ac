def main():
    print("monitor_node")
