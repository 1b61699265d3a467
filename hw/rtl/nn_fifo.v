// Synchronous FIFO, DEPTH a power of two. The head is read combinationally (distributed RAM),
// so a consumer sees the oldest entry in the cycle it becomes non-empty. Push while full and
// pop while empty are ignored: the producer is held by !full, the consumer by !empty.
`default_nettype none
module nn_fifo #(
  parameter integer W = 8,
  parameter integer DEPTH = 8
) (
  input  wire         clk,
  input  wire         rst,
  input  wire         push,
  input  wire [W-1:0] din,
  input  wire         pop,
  output wire [W-1:0] head,
  output wire         full,
  output wire         empty
);
  localparam integer AW = $clog2(DEPTH);
  generate
    if (DEPTH < 2 || (DEPTH & (DEPTH - 1)) != 0) begin : bad_depth
      nn_param_check_failed_fifo_depth_must_be_a_power_of_two_at_least_2 u_fail ();
    end
  endgenerate
  reg [W-1:0] mem [0:DEPTH-1];
  reg [AW-1:0] rd_ptr, wr_ptr;
  reg [AW:0] count;
  wire do_push = push && !full;
  wire do_pop = pop && !empty;
  assign head = mem[rd_ptr];
  assign full = count == DEPTH[AW:0];
  assign empty = count == {(AW + 1){1'b0}};
  always @(posedge clk) begin
    if (do_push) mem[wr_ptr] <= din;
    if (rst) begin
      rd_ptr <= {AW{1'b0}};
      wr_ptr <= {AW{1'b0}};
      count <= {(AW + 1){1'b0}};
    end else begin
      if (do_push) wr_ptr <= wr_ptr + 1'b1;
      if (do_pop) rd_ptr <= rd_ptr + 1'b1;
      // one adder per direction, in parallel: no two carry chains in series
      if (do_push && !do_pop) count <= count + 1'b1;
      else if (do_pop && !do_push) count <= count - 1'b1;
    end
  end
endmodule
`default_nettype wire
